"""What a scenario's own settings do to ``--set`` values: the checks ``run`` makes before any work.

:func:`shadowed_sets`: a ``--set controller.KEY`` / ``plant.KEY`` that a variant or a
``[modes.<name>]`` table overrides (refused when no run would use it, a note when some do not);
:func:`literal_notes`: the settings ``predictor = attractor_literal`` replaces although given.
"""
from __future__ import annotations

__all__ = ["shadowed_sets", "literal_notes"]


def shadowed_sets(scenario, sets) -> tuple[list[str], list[str]]:
    """``--set controller.KEY`` / ``plant.KEY`` values that a variant or a ``[modes.<name>]``
    table of the scenario overrides: (errors for a value that no run would use, notes for one
    that some runs do not use).

    A ``[[variants]]`` entry wins over ``--set`` (the variants are the scenario's point), and
    ``--set`` cannot reach into a variant, so a value every variant overrides would change
    nothing while the report's settings showed it: that is refused, naming what to do instead.
    """
    errors, notes = [], []
    variants = list(scenario.variants) or [None]
    for text, section, key in _user_sets(sets):
        shadow, unused = _shadows(scenario, variants, section, key)
        if not shadow:
            continue
        said = ", ".join(f"{w}: {val!r}" for w, val in shadow.items())
        if unused < len(variants) * len(scenario.modes):
            notes.append(f"--set {text} does not apply where the scenario sets {section}.{key} "
                         f"itself ({said}); the other runs use it")
        elif any(w.startswith("variant ") for w in shadow):
            errors.append(
                f"--set {text} would change no run: every variant of {scenario.name} sets "
                f"{section}.{key} ({said}), and a variant's value wins. Run the variant you mean "
                f"on a scenario without variants (e.g. `attractor-dob run paper --set "
                f"controller.Ts=... --set {text}`) or copy the scenario file and edit its "
                f"[[variants]]")
        else:
            errors.append(f"--set {text} would change no run: every mode's [modes.<name>] table "
                          f"sets {key} ({said}); use --set modes.<name>.{key}=... instead")
    return errors, notes


def literal_notes(scenario) -> list[str]:
    """A note for each setting that ``predictor = attractor_literal`` replaces in a run although
    the scenario or ``--set`` gave it away from its default (the FMUs log the same as a
    warning): an override is said, never silent."""
    from dobcore.fmu.variables import params_from_values
    from dobcore.params import literal_overrides

    out = []
    for spec in scenario.runs():
        if spec.controller.get("predictor") != "attractor_literal":
            continue
        given = params_from_values(spec.controller).attractor
        for name, value, used in literal_overrides(given):
            out.append(f"run {spec.key}: predictor attractor_literal uses {name} = {used!r}, not the "
                       f"given {value!r} (mode attractor uses it)")
    return out


def _user_sets(sets) -> list[tuple[str, str, str]]:
    """The ``--set`` values of a controller or plant key: (text, section, key) each."""
    out = []
    for s in sets or ():
        if "=" not in s:
            continue
        path, value = s.split("=", 1)
        parts = path.strip().split(".")
        if len(parts) == 2 and parts[0] in ("controller", "plant"):
            out.append((s.strip(), parts[0], parts[1]))
    return out


def _shadows(scenario, variants: list, section: str, key: str) -> tuple[dict, int]:
    """Where the scenario sets ``section.key`` itself (-> its value), and how many of its
    (variant, mode) runs do not use a ``--set`` of it."""
    shadow, unused = {}, 0
    for v in variants:
        vt = {} if v is None else (v.controller if section == "controller" else v.plant)
        if key in vt:
            shadow[f"variant {v.label}"] = vt[key]
        for m in scenario.modes:
            mt = scenario.mode_overrides.get(m, {}) if section == "controller" else {}
            if key in mt:
                shadow[f"mode {m}"] = mt[key]
            unused += key in vt or key in mt
    return shadow, unused
