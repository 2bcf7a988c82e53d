"""Reference results and ``attractor-dob check``: the band's arithmetic on analytic signals, the CSV
reader's refusals, the shipped references against a fresh build, and one independent fact
(the controller alone, replayed on the closed loop's recorded measurements, gives the closed
loop's torques bit for bit)."""
from __future__ import annotations

import numpy as np
import pytest

from harness.cli import main
from harness.crosscheck import REFERENCE_DIR
from harness.crosscheck.generate import write_references
from harness.crosscheck.models import MODELS
from harness.crosscheck.table import TableError, pick_column, read_table, write_table
from harness.crosscheck.tube import Tolerance, compare_signal

T = np.linspace(0.0, 10.0, 1001)


def test_identical_signal_passes_and_a_shift_fails_where_it_leaves_the_band():
    ref = np.sin(T)
    assert compare_signal("s", T, ref, T, ref, Tolerance(rel_tol=1e-3)) is None
    shift = 0.01
    dev = compare_signal("s", T, ref, T + shift, ref, Tolerance(rel_tol=1e-3))
    # |sin(t) - sin(t - d)| ~ d |cos(t)| exceeds 1e-3 * range(2) = 2e-3 first where |cos t| > 0.2
    first = T[np.argmax(np.abs(ref - np.interp(T, T + shift, ref, left=np.nan)) > 2e-3 + 1e-9)]
    assert dev is not None and dev.first_time == pytest.approx(0.0)   # t = 0 is not covered
    inside = compare_signal("s", T[2:], ref[2:], T + shift, ref, Tolerance(rel_tol=1e-3))
    assert inside.first_time == pytest.approx(first) or inside.first_time == pytest.approx(T[2])
    assert inside.worst_excess == pytest.approx(shift - 2e-3, rel=0.05)


def _held(delay: float) -> np.ndarray:
    """A signal held over samples of 0.1 s whose sample k is sin(1.7 k) (not periodic in k),
    delayed by ``delay`` s."""
    k = np.maximum(np.floor(np.round((T - delay) / 0.1, 9)), 0)
    return np.sin(1.7 * k)


def test_a_sampled_signal_one_sample_late_passes_only_with_the_time_tolerance():
    ref = _held(0.0)
    assert compare_signal("u", T, ref, T, _held(0.1), Tolerance(dt=0.1)) is None
    # one early: out only over the last sample, whose successor the reference never shows
    early = compare_signal("u", T, ref, T, _held(-0.1), Tolerance(dt=0.1))
    assert early is None or early.first_time >= 9.9 - 1e-9
    dev = compare_signal("u", T, ref, T, _held(0.1), Tolerance(dt=0.0))
    assert dev is not None and dev.n_out > 0.9 * T.size
    assert compare_signal("u", T, ref, T, _held(0.2), Tolerance(dt=0.1)) is not None


def test_non_finite_or_short_results_leave_the_band():
    ref = np.cos(T)
    bad = ref.copy()
    bad[500] = np.nan
    dev = compare_signal("s", T, ref, T, bad, Tolerance())
    assert dev.first_time == pytest.approx(T[500]) and dev.n_out >= 1
    short = compare_signal("s", T, ref, T[:800], ref[:800], Tolerance())
    assert short.first_time == pytest.approx(T[800]) and short.n_out == T.size - 800


def test_tolerances_refuse_negative_or_nan():
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="rel_tol"):
            Tolerance(rel_tol=bad)


def test_reader_names_the_line_and_columns_are_found_by_suffix(tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("time,plant.theta1,controller.tau1\n0,1,2\n0.1,x,3\n")
    with pytest.raises(TableError, match="line 3"):
        read_table(p)
    p.write_text("time,plant.theta1,controller.theta1\n0,1,2\n0.1,1,3\n")
    t = read_table(p)
    with pytest.raises(TableError, match="several columns"):
        pick_column(t, "theta1")
    assert pick_column(t, "theta1", {"theta1": "plant.theta1"}) == "plant.theta1"
    p.write_text("time,a\n1,1\n0,1\n")
    with pytest.raises(TableError, match="non-decreasing"):
        read_table(p)


def test_shipped_references_are_what_this_build_gives(dist, tmp_path):
    write_references(dist, tmp_path)
    for m in MODELS:
        for f in sorted((REFERENCE_DIR / m.name).iterdir()):
            assert (tmp_path / m.name / f.name).read_bytes() == f.read_bytes(), \
                f"{f} is stale: run attractor-dob reference"


def test_controller_alone_replays_the_closed_loop_bit_for_bit():
    loop = read_table(REFERENCE_DIR / "ClosedLoop" / "ClosedLoop_ref.csv")
    alone = read_table(REFERENCE_DIR / "AttractorDOB" / "AttractorDOB_ref.csv")
    assert np.array_equal(loop.time, alone.time)
    for name in ("tau1", "d_est1", "d_fb1"):
        assert np.array_equal(loop.columns[name], alone.columns[name]), name


def test_cli_exit_codes_and_the_named_signal(tmp_path, capsys):
    ref = read_table(REFERENCE_DIR / "ClosedLoop" / "ClosedLoop_ref.csv")
    ok = write_table(tmp_path / "ok.csv", ref.time, ref.columns)
    assert main(["check", str(ok), "--model", "ClosedLoop"]) == 0
    shifted = write_table(tmp_path / "late.csv", ref.time + 0.05, ref.columns)
    assert main(["check", str(shifted), "--model", "ClosedLoop"]) == 1
    out = capsys.readouterr().out
    assert "FAIL theta1: leaves the band at t = 0 s" in out and "result leaves the reference band" in out
    assert main(["check", str(ok), "--model", "Nope"]) == 2
    assert "models: ClosedLoop, DoublePendulum, AttractorDOB" in capsys.readouterr().out
