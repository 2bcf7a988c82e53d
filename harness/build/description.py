"""Completes the controller FMU's modelDescription.xml from the variable table.

pythonfmu writes names, causalities and start values; this adds what a host needs beyond that:
units (with a UnitDefinitions block), the log categories, min/max, the FMU-state capabilities,
``needsExecutionTool="false"``, and a complete ModelStructure.

``needsExecutionTool``: FMI 2.0 sets it true when "a tool is needed to execute the model and the
FMU just contains the communication to this tool" (tool coupling). This FMU contains the model
itself -- its Python code, the compiled kernel and the loader -- and runs it inside the host's
process; the Python runtime it starts is a shared library dependency of that code, like a C
runtime, not a tool it talks to. So false, which also lets PyFMI load it (PyFMI refuses FMUs that
declare the flag). The table is :data:`dobcore.fmu.variables.VARIABLES`, the same one
the slave registers from, so the XML cannot drift from the code.

ModelStructure: outputs change only inside fmi2DoStep (a sampled controller has no direct
feedthrough at a communication point), so every ``Outputs/Unknown`` has ``dependencies=""``.
Outputs are ``initial="calculated"`` at the end of initialisation (zero torque and feedback,
the reference at the start time), so they are listed in ``InitialUnknowns``; ``ref1``/``ref2``
depend there on ``theta1_ref``/``theta2_ref`` (used when ``ref_source = input``).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

from dobcore.fmu.variables import VARIABLES, value_reference

__all__ = ["patch_model_description", "UNITS", "LOG_CATEGORIES"]

#: The log categories of both controller FMUs (fmu_src/fmi2/adob_gate.c answers them): warnings and errors reach
#: the host whatever is enabled; fmi2SetDebugLogging with a list enables exactly the categories named.
LOG_CATEGORIES = {
    "logEvents": "one-time information: initialised, the Python used, chosen settings (on with logging on and no "
                 "category list)",
    "logSteps": "per-step tracing, one line per fmi2DoStep (only when named in fmi2SetDebugLogging)",
    "logAll": "every category except logSteps",
    "logStatusWarning": "warnings (always delivered)",
    "logStatusDiscard": "discards (always delivered)",
    "logStatusError": "errors (always delivered)",
    "logStatusFatal": "fatal errors (always delivered)",
}

#: SI base-unit exponents of every unit the controller uses.
UNITS = {
    "rad": {"rad": "1"},
    "rad/s": {"rad": "1", "s": "-1"},
    "N.m": {"kg": "1", "m": "2", "s": "-2"},
    "kg.m2": {"kg": "1", "m": "2"},
    "s": {"s": "1"},
    "Hz": {"s": "-1"},
    "1/s": {"s": "-1"},
    "1/s2": {"s": "-2"},
}

_INITIAL_DEPENDS = {"ref1": "theta1_ref", "ref2": "theta2_ref"}


def patch_model_description(xml_text: str) -> str:
    """``xml_text`` (pythonfmu's modelDescription.xml of the controller) completed from the
    variable table: capabilities, UnitDefinitions, units and bounds, outputs ``initial="calculated"``
    and a new ModelStructure (see the module's text). A variable order or value reference that is
    not the table's raises RuntimeError."""
    root = ET.fromstring(xml_text)
    _set_capabilities(root)
    _replace_unit_definitions(root)
    _replace_log_categories(root)
    _complete_variables(root)
    _replace_model_structure(root)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode")


def _set_capabilities(root: ET.Element) -> None:
    """The CoSimulation flags (no execution tool, variable step, FMU states) and a description."""
    cs = root.find("CoSimulation")
    cs.set("needsExecutionTool", "false")
    cs.set("canHandleVariableCommunicationStepSize", "true")
    cs.set("canGetAndSetFMUstate", "true")
    cs.set("canSerializeFMUstate", "true")
    root.set("description", root.get("description", "AttractorDOB controller"))


def _replace_unit_definitions(root: ET.Element) -> None:
    """A UnitDefinitions block of the units the table uses (:data:`UNITS`), in place of any old one."""
    # UnitDefinitions must come before ModelVariables (and after LogCategories? no: the
    # schema order is UnitDefinitions, TypeDefinitions, LogCategories, DefaultExperiment, ...)
    for old in root.findall("UnitDefinitions"):
        root.remove(old)
    used = sorted({v.unit for v in VARIABLES if v.unit})
    units = ET.Element("UnitDefinitions")
    for name in used:
        u = ET.SubElement(units, "Unit", name=name)
        ET.SubElement(u, "BaseUnit", UNITS[name])
    children = list(root)
    first = next(i for i, c in enumerate(children) if c.tag not in ("CoSimulation", "ModelExchange"))
    root.insert(first, units)


def _replace_log_categories(root: ET.Element) -> None:
    """The LogCategories block of :data:`LOG_CATEGORIES`, in place of pythonfmu's (after the type and unit
    definitions, before DefaultExperiment: the schema's order)."""
    for old in root.findall("LogCategories"):
        root.remove(old)
    cats = ET.Element("LogCategories")
    for name, description in LOG_CATEGORIES.items():
        ET.SubElement(cats, "Category", name=name, description=description)
    children = list(root)
    after = ("CoSimulation", "ModelExchange", "UnitDefinitions", "TypeDefinitions")
    first = next((i for i, c in enumerate(children) if c.tag not in after), len(children))
    root.insert(first, cats)


def _complete_variables(root: ET.Element) -> None:
    """Each ScalarVariable checked against its table entry (same order, value reference = table
    position) and given its unit, min/max and, for an output, ``initial="calculated"``."""
    svs = root.find("ModelVariables").findall("ScalarVariable")
    if [sv.get("name") for sv in svs] != [v.name for v in VARIABLES]:
        raise RuntimeError("pythonfmu registered the variables in another order than the table")
    for sv, v in zip(svs, VARIABLES):
        if int(sv.get("valueReference")) != value_reference(v.name):
            raise RuntimeError(f"value reference of {v.name} is not its table position")
        _complete_variable(sv, v)


def _complete_variable(sv: ET.Element, v) -> None:
    """Unit (Real), min/max (Real, Integer) and the output's ``initial`` on one ScalarVariable."""
    typed = sv[0]
    if v.unit and v.type == "Real":
        typed.set("unit", v.unit)
    if v.min is not None and v.type in ("Real", "Integer"):
        typed.set("min", repr(v.min) if v.type == "Real" else str(int(v.min)))
    if v.max is not None and v.type in ("Real", "Integer"):
        typed.set("max", repr(v.max) if v.type == "Real" else str(int(v.max)))
    if v.causality == "output":
        sv.set("initial", "calculated")
        typed.attrib.pop("start", None)


def _replace_model_structure(root: ET.Element) -> None:
    """A new ModelStructure: every output in Outputs (no dependencies) and in InitialUnknowns
    (``ref1``/``ref2`` depending on their reference inputs, :data:`_INITIAL_DEPENDS`)."""
    index = {v.name: i + 1 for i, v in enumerate(VARIABLES)}
    old = root.find("ModelStructure")
    root.remove(old)
    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    inits = ET.SubElement(ms, "InitialUnknowns")
    for v in VARIABLES:
        if v.causality == "output":
            ET.SubElement(outs, "Unknown", index=str(index[v.name]), dependencies="")
            dep = _INITIAL_DEPENDS.get(v.name)
            ET.SubElement(inits, "Unknown", index=str(index[v.name]),
                          dependencies=str(index[dep]) if dep else "")
