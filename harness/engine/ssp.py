"""``dist/ClosedLoop.ssp``: the closed loop as an SSP 1.0 archive, written from :mod:`harness.engine.connections`.

The archive holds::

    SystemStructure.ssd           the system "ClosedLoop": both components, their connectors
                                  (connected inputs/outputs and the recorded outputs), every
                                  connection, the paper scenario's parameter values (mode
                                  attractor) as an inline ssv:ParameterSet per component, and the
                                  DefaultExperiment (0..t_end, with the OSP fixed-step
                                  annotation giving the communication step, and an annotation
                                  of this project saying why it is that step)
    resources/DoublePendulum.fmu
    resources/AttractorDOB.fmu

Communication step: ``dist/ClosedLoop.ssp`` carries Ts / :data:`SSP_COMM_DIVISOR` = Ts / 10
(1 ms at the paper's Ts = 10 ms), not Ts. Every SSP host is a Jacobi master: both FMUs step from
the values exchanged at the last communication point, so the plant receives the controller's
torque one communication step late. At a step of Ts that is a whole controller sample of delay
on top of the sampling, and the paper's loop (DOB cutoff g = 100 rad/s, g Ts = 1) saturates its
torque; at Ts / 10 the delay is a tenth of a sample and the loop stays close to the sampled
(Gauss-Seidel) loop of :mod:`harness.engine.master`. ``write_ssp(dist, step=...)`` writes another step
(a divisor of Ts); :func:`write_ssp_for` (one SSP per run of ``run --engine fmpy-ssp|libcosim``)
takes the step the scenario asks for (Ts / comm_divisor).

Parameter names in a component's binding are its FMU variable names (SSP 1.0, TParameterBindings).
:func:`write_ssp` validates the .ssd against the SSP 1.0 schema that fmpy ships before it
writes the archive. Tools run the loop as Jacobi (both FMUs step from the values exchanged at
the last communication point); see :mod:`harness.engine.master`.
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

from harness.engine.connections import COMPONENTS, CONNECTIONS, CONTROLLER, PLANT, RECORDED

__all__ = ["write_ssp", "write_ssp_for", "ssd_xml", "paper_parameters", "SSP_NAME", "SYSTEM_NAME",
           "SSP_COMM_DIVISOR", "STEP_ANNOTATION"]

SSP_NAME = "ClosedLoop.ssp"
SYSTEM_NAME = "ClosedLoop"
SSP_MODE = "attractor"
#: Communication steps per controller sample in ``dist/ClosedLoop.ssp`` (see the module docstring).
SSP_COMM_DIVISOR = 10
#: Type of the DefaultExperiment annotation that gives the communication step and its reason.
STEP_ANNOTATION = "org.attractor-dob.communication-step"

_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "adob": "urn:attractor-dob:ssp-annotations",
}

_STEP_REASON = ("SSP hosts are Jacobi masters: the plant receives the controller's torque one "
                "communication step, 1/stepsPerSample of a controller sample, late. At a step of Ts "
                "the paper's loop saturates its torque; harness.engine.ssp.write_ssp writes Ts/10 by default "
                "(a tenth of a sample).")


def paper_parameters(mode: str = SSP_MODE) -> tuple[dict, dict, dict]:
    """``(controller_values, plant_values, experiment)`` of the paper scenario for ``mode``.

    Plant values include the initial state (theta1_0 ..) and solver_step from the scenario;
    ``experiment`` is ``{"t_end": s, "step": s}`` with step = Ts / comm_divisor.
    """
    from harness.scenario.scenarios import load_scenario

    sc = load_scenario("paper")
    spec = next((s for s in sc.runs() if s.mode == mode), None)
    if spec is None:
        raise ValueError(f"the paper scenario has no mode {mode!r}")
    return (dict(spec.controller), dict(spec.plant),
            {"t_end": spec.t_end, "step": spec.Ts / spec.comm_divisor})


def _types(component: str) -> dict:
    if component == PLANT.name:
        from plant_model.variables import VARIABLES
        return {v.name: "Real" for v in VARIABLES}
    from dobcore.fmu.variables import VARIABLES
    return {v.name: v.type for v in VARIABLES}


def _literal(typ: str, value) -> str:
    if typ == "Real":
        return repr(float(value))
    if typ == "Integer":
        return str(int(value))
    if typ == "Boolean":
        return "true" if value else "false"
    return str(value)


def _connectors(component: str) -> list[str]:
    types = _types(component)
    rows, seen = [], set()
    for c in CONNECTIONS:  # inputs first, then outputs
        if c.end_element == component and c.end_connector not in seen:
            rows.append((c.end_connector, "input"))
            seen.add(c.end_connector)
    for c in CONNECTIONS:
        if c.start_element == component and c.start_connector not in seen:
            rows.append((c.start_connector, "output"))
            seen.add(c.start_connector)
    for name, _ in RECORDED[component]:
        if name not in seen:
            rows.append((name, "output"))
            seen.add(name)
    out = ["        <ssd:Connectors>"]
    for name, kind in rows:
        out.append(f'          <ssd:Connector name="{name}" kind="{kind}"><ssc:{types[name]}/></ssd:Connector>')
    out.append("        </ssd:Connectors>")
    return out


def _bindings(component: str, values: dict, set_name: str) -> list[str]:
    types = _types(component)
    out = ["        <ssd:ParameterBindings>",
           '          <ssd:ParameterBinding type="application/x-ssp-parameter-set">',
           "            <ssd:ParameterValues>",
           f'              <ssv:ParameterSet version="1.0" name="{set_name}">',
           "                <ssv:Parameters>"]
    for name, value in values.items():
        if name not in types:
            raise KeyError(f"{component} has no variable {name!r}")
        t = types[name]
        out.append(f'                  <ssv:Parameter name="{name}"><ssv:{t} value={quoteattr(_literal(t, value))}/>'
                   f"</ssv:Parameter>")
    out += ["                </ssv:Parameters>", "              </ssv:ParameterSet>",
            "            </ssd:ParameterValues>", "          </ssd:ParameterBinding>",
            "        </ssd:ParameterBindings>"]
    return out


def ssd_xml(controller_values: dict, plant_values: dict, *, t_end: float, step: float,
            set_name: str = "paper") -> str:
    """The SystemStructure.ssd text for these parameter values and experiment."""
    values = {PLANT.name: plant_values, CONTROLLER.name: controller_values}
    Ts = _controller_Ts(controller_values)
    per_sample = Ts / step
    ns = " ".join(f'xmlns:{k}="{v}"' for k, v in _NS.items())
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<ssd:SystemStructureDescription {ns} version="1.0" name="{SYSTEM_NAME}" '
           'generationTool="attractor-dob harness.engine.ssp">',
           f'  <ssd:System name="{SYSTEM_NAME}" description="double pendulum (plant) in closed loop with the '
           f'attractor-predictor DOB controller; parameter set {set_name}; communication step '
           f'{step!r} s = Ts/{per_sample:.6g} (see the DefaultExperiment annotation {STEP_ANNOTATION})">',
           "    <ssd:Elements>"]
    for comp in COMPONENTS:
        out.append(f'      <ssd:Component name="{comp.name}" type="application/x-fmu-sharedlibrary" '
                   f'source="resources/{comp.fmu}">')
        out += _connectors(comp.name)
        out += _bindings(comp.name, values[comp.name], set_name)
        out.append("      </ssd:Component>")
    out += ["    </ssd:Elements>", "    <ssd:Connections>"]
    for c in CONNECTIONS:
        out.append(f'      <ssd:Connection startElement="{c.start_element}" startConnector="{c.start_connector}" '
                   f'endElement="{c.end_element}" endConnector="{c.end_connector}"/>')
    out += ["    </ssd:Connections>", "  </ssd:System>",
            f'  <ssd:DefaultExperiment startTime="0.0" stopTime="{t_end!r}">',
            "    <ssd:Annotations>",
            '      <ssc:Annotation type="com.opensimulationplatform">',
            f'        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{step!r}"/></osp:Algorithm>',
            "      </ssc:Annotation>",
            f'      <ssc:Annotation type="{STEP_ANNOTATION}">',
            f'        <adob:CommunicationStep stepSize="{step!r}" controllerSamplePeriod="{Ts!r}" '
            f'stepsPerSample="{per_sample:.6g}" reason={quoteattr(_STEP_REASON)}/>',
            "      </ssc:Annotation>",
            "    </ssd:Annotations>",
            "  </ssd:DefaultExperiment>",
            "</ssd:SystemStructureDescription>", ""]
    return "\n".join(out)


def _validate(text: str) -> None:
    """Validate against the SSP 1.0 schema shipped with fmpy (the one its runner uses)."""
    from lxml import etree
    from fmpy.ssp.ssd import validate_tree
    validate_tree(etree.fromstring(text.encode()), "SystemStructureDescription.xsd")


def _controller_Ts(controller_values: dict) -> float:
    from dobcore.fmu.variables import BY_NAME
    return float(controller_values.get("Ts", BY_NAME["Ts"].start))


def write_ssp(dist: Path, step: float | None = None) -> Path:
    """Write ``dist/ClosedLoop.ssp`` from the FMUs in ``dist`` and the paper scenario (mode
    attractor) at communication step ``step`` s (default Ts / :data:`SSP_COMM_DIVISOR`, see
    the module docstring for why); return its path."""
    ctrl, plant, exp = paper_parameters()
    Ts = _controller_Ts(ctrl)
    step = Ts / SSP_COMM_DIVISOR if step is None else float(step)
    M = round(Ts / step)
    if not step > 0 or M < 1 or abs(M * step - Ts) > 1e-9 * Ts:
        raise ValueError(f"step = {step!r} s: the SSP's communication step must be Ts / M for a "
                         f"whole M >= 1 (Ts = {Ts!r} s)")
    return write_ssp_for(Path(dist) / SSP_NAME, Path(dist), ctrl, plant,
                         t_end=exp["t_end"], step=step, set_name=f"paper-{SSP_MODE}")


def write_ssp_for(path: Path, dist: Path, controller_values: dict, plant_values: dict, *,
                  t_end: float, step: float, set_name: str = "paper") -> Path:
    """Write an SSP at ``path`` for these parameter values, with the FMUs of ``dist``
    (what the SSP engines of :mod:`harness.engine` do for every run)."""
    path, dist = Path(path), Path(dist)
    for comp in COMPONENTS:
        if not (dist / comp.fmu).is_file():
            raise FileNotFoundError(f"{dist / comp.fmu} is missing: build the FMUs first")
    text = ssd_xml(controller_values, plant_values, t_end=t_end, step=step, set_name=set_name)
    _validate(text)
    tmp = path.with_suffix(".ssp.part")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", text)
        for comp in COMPONENTS:
            z.write(dist / comp.fmu, f"resources/{comp.fmu}")
    tmp.replace(path)
    return path
