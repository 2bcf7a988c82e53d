"""Limits a scenario (and a sweep spec) is checked against before anything runs.

- The record of a run (t_end / Ts samples x the recorded signals x 8 bytes) must fit in
  ``scenarios.MAX_RECORD_BYTES`` (2 GB): t_end = 1e9 s is a ScenarioError naming the value and
  the largest t_end allowed, not a MemoryError; t_end must cover at least one sample and be a
  finite number > 0.
- A mode name is 1..64 letters, digits, '_' or '-' starting with a letter (a variant label
  1..64 printable characters): 300 characters, a NUL or another control character is refused.

Errors are one line; the CLI exits 2 before any FMU is loaded.
"""
from __future__ import annotations

import pytest

from harness.cli import main
from harness.scenario.scenarios import ScenarioError, load_scenario
from harness.sweep import SweepError, expand, load_spec

LONG = "m" * 300


def _one_line(exc) -> str:
    msg = str(exc.value)
    assert "\n" not in msg and "\r" not in msg and "\x00" not in msg, msg
    return msg


def _no_fmu(monkeypatch):
    """Fail the test if anything tries to load an FMU or a reference run."""
    import harness.pipeline
    import harness.engine.master

    def boom(*a, **k):
        raise AssertionError("an FMU session or a run started")
    monkeypatch.setattr(harness.engine.master, "shared_session", boom)
    monkeypatch.setattr(harness.pipeline, "run_scenario", boom)


# -- t_end -------------------------------------------------------------------------------------
def test_t_end_1e9_is_refused_naming_value_and_limit():
    with pytest.raises(ScenarioError) as exc:
        load_scenario("paper", ["scenario.t_end=1e9"])
    msg = _one_line(exc)
    assert "scenario.t_end = 1000000000.0" in msg
    assert "2 GB" in msg and "Ts = 0.01" in msg
    assert "t_end <= 156250" in msg        # 2e9 B / (16 signals x 8 B) x 0.01 s


def test_record_limit_uses_each_runs_sample_time():
    """ts-sweep's 1 ms variant reaches the limit 10x sooner than the paper's 10 ms."""
    load_scenario("paper", ["scenario.t_end=150000.0"])               # 1.5e7 samples: 1.92 GB
    with pytest.raises(ScenarioError, match=r"t_end <= 156250 s"):
        load_scenario("paper", ["scenario.t_end=160000.0"])
    load_scenario("ts-sweep", ["scenario.t_end=15000.0"])
    with pytest.raises(ScenarioError, match=r"Ts = 0\.001 s.*variant Ts=1ms") as exc:
        load_scenario("ts-sweep", ["scenario.t_end=16000.0"])
    assert "t_end <= 15625 s" in _one_line(exc)


@pytest.mark.parametrize("value, match", [
    ("nan", "finite number"), ("inf", "finite number"), ("-inf", "finite number"),
    ("0.0", "must be > 0"), ("-5.0", "must be > 0"), ('"long"', "finite number"),
])
def test_non_finite_or_non_positive_t_end(value, match):
    with pytest.raises(ScenarioError, match=rf"scenario\.t_end = .*{match}"):
        load_scenario("paper", [f"scenario.t_end={value}", "scenario.metrics_from=0.0"])


def test_t_end_shorter_than_one_sample():
    with pytest.raises(ScenarioError, match=r"scenario\.t_end = 0\.004 s.*one controller "
                                            r"sample.*Ts = 0\.01 s"):
        load_scenario("paper", ["scenario.t_end=0.004", "scenario.metrics_from=0.0"])


def test_cli_run_huge_t_end_exits_2_before_any_fmu(tmp_path, capsys, monkeypatch):
    _no_fmu(monkeypatch)
    out = tmp_path / "out"
    assert main(["run", "paper", "--set", "scenario.t_end=1e9", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: scenario.t_end = 1000000000.0") and "\n" not in err
    assert not out.exists()


def test_sweep_huge_t_end_is_refused_at_expand(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text('[sweep]\nmodes = ["estimate"]\nengine = "reference"\nt_end = 1e9\n'
                    '[grid]\n"controller.q" = [2, 3]\n')
    with pytest.raises(SweepError, match=r"point 0 .*scenario\.t_end = 1000000000\.0.*2 GB"):
        expand(load_spec(spec))


# -- mode names ----------------------------------------------------------------------------------
BAD_MODES = [LONG, "est\x00imate", "a\nb", "tab\there", "esc\x1b[31m", "", "9lives",
             "with space", "dot.ted", "../up"]


@pytest.mark.parametrize("name", BAD_MODES)
def test_bad_mode_name_with_its_own_table_is_refused(tmp_path, name):
    """Even a mode with its own [modes.<name>] predictor (otherwise a valid mode)."""
    import json
    p = tmp_path / "sc.toml"
    key = json.dumps(name)   # a TOML basic string: \u0000 etc. escaped
    p.write_text(f'[scenario]\nname = "x"\nt_end = 6.0\nmetrics_from = 3.0\n'
                 f'modes = ["estimate", {key}]\n[modes.{key}]\npredictor = "attractor"\n')
    with pytest.raises(ScenarioError) as exc:
        load_scenario(str(p))
    msg = _one_line(exc)
    assert "mode name" in msg and "64" in msg and "letter" in msg
    assert len(msg) < 400                    # the 300 characters are not repeated in full
    if name == LONG:
        assert "300 characters" in msg


def test_bad_mode_name_in_overrides_only_is_refused():
    """A [modes.<name>] table that no run uses is still checked (its name is a TOML key)."""
    from harness.scenario.scenarios import from_dict
    data = {"scenario": {"name": "x", "modes": ["estimate"]},
            "modes": {"a\x00b": {"predictor": "attractor"}}}
    with pytest.raises(ScenarioError, match=r"\[modes\] key = 'a\\x00b'.*mode name") as exc:
        from_dict(data)
    _one_line(exc)


def test_good_mode_names_still_work():
    sc = load_scenario("paper", ['scenario.modes=["estimate", "my-mode_2"]',
                                 'modes.my-mode_2.predictor="attractor"'])
    assert sc.modes == ("estimate", "my-mode_2")
    m64 = "m" * 64
    load_scenario("paper", [f'scenario.modes=["{m64}"]', f'modes.{m64}.predictor="linear"'])


@pytest.mark.parametrize("label", ["x" * 65, "Ts\x00=1ms", "a\nb"])
def test_bad_variant_label_is_refused(label):
    import harness.scenario.scenarios as sc_mod
    data = {"scenario": {"name": "v", "t_end": 6.0, "metrics_from": 3.0,
                         "modes": ["estimate"]},
            "variants": [{"label": label, "controller": {"Ts": 0.005}}]}
    with pytest.raises(ScenarioError, match=r"variants\[0\]\.label") as exc:
        sc_mod.from_dict(data)
    _one_line(exc)


@pytest.mark.parametrize("name", [LONG, "est\x00imate", "a\x7fb"])
def test_sweep_spec_bad_mode_name(tmp_path, name):
    import json
    spec = tmp_path / "spec.toml"
    spec.write_text(f'[sweep]\nmodes = [{json.dumps(name)}]\nengine = "reference"\n'
                    f'[fixed]\n{json.dumps("modes." + name + ".predictor")} = "attractor"\n'
                    f'[grid]\n"controller.q" = [2, 3]\n')
    with pytest.raises(SweepError, match=r"sweep\.modes.*mode name.*64") as exc:
        load_spec(spec)
    assert "\x00" not in str(exc.value) and len(str(exc.value)) < 400


def test_cli_sweep_bad_mode_exits_2_before_any_fmu(tmp_path, capsys, monkeypatch):
    _no_fmu(monkeypatch)
    spec = tmp_path / "spec.toml"
    spec.write_text('[sweep]\nmodes = ["est\\u0000imate"]\n[grid]\n"controller.q" = [2]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: sweep.modes") and "\n" not in err
    assert not out.exists()
