"""The ``embed`` subcommand on CSV files it writes: outputs, TOML, and clear errors."""
from __future__ import annotations

import argparse
import json
import tomllib

import numpy as np
import pytest

from dobcore.errors import ParameterError
from dobcore.params import AttractorParams
from harness.cli import embed as cmd_embed
from harness.embedding.io import load_series

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
TS = 0.01


def parse(argv):
    parser = argparse.ArgumentParser(prog="attractor-dob")
    cmd_embed.register(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


def write_csv(path, t, columns: dict):
    names = ["time", *columns]
    data = np.column_stack([t, *columns.values()])
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="")
    return path


@pytest.fixture
def periodic_csv(tmp_path):
    t = np.arange(1500) * TS
    d = np.sin(2 * np.pi * t / 0.5) + 0.3 * np.sin(4 * np.pi * t / 0.5 + 0.4)  # period 0.5 s
    return write_csv(tmp_path / "run.csv", t, {"d_est1": d, "other": np.cos(t)})


def test_embed_writes_figures_json_and_a_valid_toml(periodic_csv, tmp_path, capsys):
    out = tmp_path / "embed"
    args = parse(["embed", str(periodic_csv), "--column", "d_est1", "--out", str(out),
                  "--max-dim", "4"])
    assert args.func(args) == 0
    for name in ("mutual_information", "dimension", "validation", "attractor"):
        png = out / f"{name}.png"
        assert png.read_bytes()[:8] == PNG_MAGIC and png.stat().st_size > 10_000, name
    rec = json.loads((out / "recommendation.json").read_text())
    assert rec["Ts"] == pytest.approx(TS)                     # taken from the time column
    table = tomllib.loads((out / "recommendation.toml").read_text())["controller"]
    assert table.pop("Ts") == pytest.approx(TS)                # a scenario's [controller] table
    assert table.pop("predictor") == "attractor"  # a periodic series: prediction helps
    params = AttractorParams(**table).validate(TS)            # accepted as it is
    assert params.q == rec["choice"]["q"] <= 4
    assert params.tau == pytest.approx(rec["choice"]["lag_samples"] * TS)
    assert 0.08 <= params.tau <= 0.2                          # about a quarter of 0.5 s
    assert rec["validation"]["q"] == params.q
    printed = capsys.readouterr().out
    assert "[controller]" in printed and "run it: attractor-dob run " in printed


def test_ts_option_overrides_the_time_column(periodic_csv, tmp_path):
    x, ts = load_series(periodic_csv, "d_est1", ts=0.02)
    assert ts == 0.02 and x.shape == (1500,)
    assert load_series(periodic_csv, "d_est1")[1] == pytest.approx(TS)


def test_missing_column_is_named(periodic_csv, tmp_path, capsys):
    args = parse(["embed", str(periodic_csv), "--column", "d_est9", "--out", str(tmp_path)])
    assert args.func(args) == 2
    err = capsys.readouterr().err
    assert "d_est9" in err and "d_est1" in err                # what is wrong, what exists
    assert not (tmp_path / "recommendation.toml").exists()


def test_nan_in_the_file_is_named(tmp_path):
    t = np.arange(600) * TS
    d = np.sin(t * 7.0)
    d[42] = np.nan
    path = write_csv(tmp_path / "nan.csv", t, {"d_est1": d})
    with pytest.raises(ParameterError, match=r"column d_est1.*nan on line 44"):
        load_series(path, "d_est1")


def test_no_time_column_needs_ts(tmp_path):
    path = tmp_path / "bare.csv"
    np.savetxt(path, np.sin(np.arange(600) * 0.1), header="d", comments="")
    with pytest.raises(ParameterError, match="no time column"):
        load_series(path, "d")
    assert load_series(path, "d", ts=0.005)[1] == 0.005


def test_non_uniform_time_column_is_refused(tmp_path):
    t = np.cumsum(np.r_[0.0, np.full(299, 0.01), 0.02, np.full(299, 0.01)])
    path = write_csv(tmp_path / "jitter.csv", t, {"d": np.sin(t)})
    with pytest.raises(ParameterError, match="uniformly sampled"):
        load_series(path, "d")


def test_constant_column_gives_exit_status_2(tmp_path, capsys):
    t = np.arange(600) * TS
    path = write_csv(tmp_path / "flat.csv", t, {"d": np.ones_like(t)})
    args = parse(["embed", str(path), "--column", "d", "--out", str(tmp_path / "o")])
    assert args.func(args) == 2
    assert "column d" in capsys.readouterr().err


def henon_csv(tmp_path, n: int = 900):
    x, y, out = 0.1, 0.1, []
    for _ in range(n + 300):
        x, y = 1.0 - 1.4 * x * x + y, 0.3 * x
        out.append(x)
    t = np.arange(n, dtype=float)                             # a map: Ts = 1
    return write_csv(tmp_path / "henon.csv", t, {"x": np.array(out[300:])})


def test_embed_says_which_delay_rule_won(tmp_path, capsys):
    """On the Henon map the mutual information's first minimum is spurious: the output says
    the fallback won, the JSON has every candidate, and --no-delay-fallback keeps the MI's."""
    path = henon_csv(tmp_path)
    args = parse(["embed", str(path), "--column", "x", "--out", str(tmp_path / "e"),
                  "--max-dim", "4"])
    assert args.func(args) == 0
    err = capsys.readouterr().err
    rec = json.loads((tmp_path / "e" / "recommendation.json").read_text())
    rule = rec["choice"]["delay_rule"]
    assert rule != "mutual information" and rec["choice"]["lag_samples"] == 1
    assert f"1 samples, by the {rule})" in err
    cands = rec["delay_candidates"]
    assert cands[0]["rule"] == "mutual information" and cands[0]["lag"] > 1
    assert min(c["nrmse"] for c in cands) < 0.5 * cands[0]["nrmse"]
    args = parse(["embed", str(path), "--column", "x", "--out", str(tmp_path / "f"),
                  "--max-dim", "4", "--no-delay-fallback"])
    assert args.func(args) == 0
    fixed = json.loads((tmp_path / "f" / "recommendation.json").read_text())
    assert fixed["choice"]["delay_rule"] == "mutual information"
    assert fixed["choice"]["lag_samples"] == cands[0]["lag"]
