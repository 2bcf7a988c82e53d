"""Co-simulation of the two FMUs by harness.engine.master against the plain-Python reference loop.

Uses the FMUs built once per session (tests/conftest.py).
"""
from __future__ import annotations

import numpy as np
import pytest

from dobcore.fmu.variables import params_from_values
from harness.engine.connections import CONNECTIONS, check_against_tables, inputs_of
from harness.report import write_csv
from harness.engine.record import COLUMNS
from harness.engine.reference import run_reference_loop
from harness.scenario.scenarios import plant_params

pytestmark = [pytest.mark.fmu, pytest.mark.cosim]

T_FULL = 60.0


@pytest.fixture(scope="module")
def gs_attractor(session, paper):
    sc, runs = paper
    c, p = runs["attractor"]
    return session.run(c, p, t_end=T_FULL, x0=sc.x0, solver_step=sc.solver_step)


def test_wiring_matches_the_variable_tables():
    assert check_against_tables() == []
    assert set(inputs_of("controller")) == {"theta1", "theta2", "omega1", "omega2"}
    assert set(inputs_of("plant")) == {"tau1", "tau2"}
    assert len(CONNECTIONS) == 6


def test_gauss_seidel_reproduces_the_reference_loop(paper, gs_attractor):
    sc, runs = paper
    c, p = runs["attractor"]
    ref = run_reference_loop(params_from_values(c), plant_params(p), t_end=T_FULL,
                             solver_step=sc.solver_step, x0=sc.x0)
    r = gs_attractor
    assert r.error is None and ref.error is None
    assert len(r["time"]) == len(ref["time"]) == round(T_FULL / c["Ts"])
    assert list(r.data) == list(COLUMNS)
    for name in ("theta1", "theta2"):
        assert np.max(np.abs(r[name] - ref[name])) < 1e-9, name
    # the loop is the same loop, not just close angles: torques, estimates, predictor state
    for name in ("tau1", "d_est1", "d_fb1", "d_true1"):
        assert np.max(np.abs(r[name] - ref[name])) < 1e-6, name
    assert np.array_equal(r["predictor_ready"], ref["predictor_ready"])
    assert r["predictor_ready"][-1] == 1.0  # the attractor predictor did switch on
    assert np.max(np.abs(r["theta1"])) > 0.2  # and the arm moved


def test_communication_step_below_Ts_keeps_the_sampling(session, paper, gs_attractor):
    """Controller samples at k*Ts whatever the communication step: GS at Ts/2 is the same loop."""
    sc, runs = paper
    c, p = runs["attractor"]
    r2 = session.run(c, p, t_end=10.0, x0=sc.x0, comm_divisor=2)
    n = len(r2["time"])
    assert r2.error is None and n == 1000
    assert np.max(np.abs(r2["theta1"] - gs_attractor["theta1"][:n])) < 1e-9


def test_jacobi_delays_the_torque_and_a_finer_step_shrinks_the_delay(session, paper, gs_attractor):
    sc, runs = paper
    c, p = runs["attractor"]
    T = 10.0
    n = int(round(T / c["Ts"]))
    gs = gs_attractor["theta1"][:n]
    j1 = session.run(c, p, t_end=T, x0=sc.x0, master="jacobi")
    j10 = session.run(c, p, t_end=T, x0=sc.x0, master="jacobi", comm_divisor=10)
    e1 = np.max(np.abs(j1["theta1"] - gs))
    e10 = np.max(np.abs(j10["theta1"] - gs))
    assert e1 > 1e-4          # a one-sample delay is a different loop
    assert e10 < 0.5 * e1     # a delay of Ts/10 is closer to the sampled loop


def test_session_reuse_gives_fresh_runs(session, paper, gs_attractor):
    sc, runs = paper
    c, p = runs["attractor"]
    cl, pl = runs["linear"]
    lin = session.run(cl, pl, t_end=5.0, x0=sc.x0)
    again = session.run(c, p, t_end=5.0, x0=sc.x0)
    n = len(again["time"])
    assert np.max(np.abs(lin["theta1"] - again["theta1"])) > 1e-6  # the mode took effect
    assert np.array_equal(again["theta1"], gs_attractor["theta1"][:n])  # nothing left over


def test_a_failing_plant_call_keeps_the_partial_record(session, paper, gs_attractor, tmp_path):
    sc, runs = paper
    c, p = runs["attractor"]
    r = session.run(c, dict(p, omega_max=0.5), t_end=5.0, x0=sc.x0)
    assert r.error is not None
    assert "plant" in r.error and "fmi2DoStep" in r.error
    assert "omega_max" in r.error          # the FMU's own message
    assert "t = 1.16 s" in r.error or "t = 1.1" in r.error
    k = len(r["time"])
    assert 10 < k < 500
    assert np.array_equal(r["theta1"], gs_attractor["theta1"][:k])
    assert np.isnan(r["d_true1"][-1]) and np.isfinite(r["d_true1"][:-1]).all()
    path = write_csv(r.data, tmp_path / "partial.csv")
    from fmpy.util import read_csv
    back = read_csv(str(path))
    assert back.dtype.names[0] == "time" and len(back) == k
    assert np.array_equal(back["theta1"], r["theta1"])
    # and the session still works after the failure
    ok = session.run(c, p, t_end=1.0, x0=sc.x0)
    assert ok.error is None and len(ok["time"]) == 100


def test_a_failing_controller_initialisation_is_reported(session, paper):
    sc, runs = paper
    c, p = runs["attractor"]
    r = session.run(dict(c, tau=0.085), p, t_end=1.0, x0=sc.x0)
    assert r.error is not None and r.error.startswith("controller:")
    assert "tau = 0.085" in r.error and "multiple of Ts" in r.error
    assert len(r["time"]) == 0


def test_bad_arguments_are_refused_before_running(session, paper):
    sc, runs = paper
    c, p = runs["attractor"]
    with pytest.raises(ValueError, match="master"):
        session.run(c, p, t_end=1.0, master="seidel")
    with pytest.raises(ValueError, match="comm_divisor"):
        session.run(c, p, t_end=1.0, comm_divisor=0)
    with pytest.raises(KeyError, match="no variable 'nonsense'"):
        session.run(dict(c, nonsense=1.0), p, t_end=1.0)


def test_messages_still_reach_the_session_after_fmpy_registers_its_own_logger(session, paper, dist):
    """fmpy's logger proxy is process-global; a run re-takes it."""
    import fmpy
    seen = []
    fmpy.simulate_fmu(str(dist / "DoublePendulum.fmu"), stop_time=0.01, output_interval=0.01,
                      logger=lambda *a: seen.append(a), debug_logging=False)
    sc, runs = paper
    c, p = runs["attractor"]
    r = session.run(c, dict(p, omega_max=0.5), t_end=2.0, x0=sc.x0)
    assert r.error is not None and "omega_max" in r.error


def test_discard_is_reported_with_the_last_successful_time():
    """fmi2Discard from doStep (FMI 2.0: the step was not completed): stop and report."""
    import ctypes
    from harness.engine.master import CosimError, _Fmu

    f = _Fmu.__new__(_Fmu)
    f.name, f.messages, f.seen, f.state = "plant", [(2, "cannot reach t + h")], 0, "running"

    def last_time(comp, kind, out):
        ctypes.cast(out, ctypes.POINTER(ctypes.c_double))[0] = 1.234
        return 0
    f.component = None
    f.fn = {"fmi2GetRealStatus": last_time}
    with pytest.raises(CosimError) as e:
        f.step_failed(2, 1.23, 0.01, [])
    msg = str(e.value)
    assert "fmi2Discard" in msg and "cannot reach t + h" in msg and "1.234" in msg
    assert e.value.status == 2 and e.value.time == 1.23
    warn = []
    f.messages.append((1, "clipped"))
    f.step_failed(1, 2.0, 0.01, warn)  # a warning does not stop the run
    assert warn and "clipped" in warn[0]


def test_the_plant_table_initial_state_wins_over_the_default_x0(session, paper):
    sc, runs = paper
    c, p = runs["attractor"]
    r = session.run(c, dict(p, theta1_0=0.1, omega2_0=-0.2), t_end=0.5, x0=(0.0, 0.0, 0.0, 0.0))
    assert r["theta1"][0] == 0.1 and r["omega2"][0] == -0.2 and r["theta2"][0] == 0.0


@pytest.mark.parametrize("master,M", [("gauss-seidel", 1), ("gauss-seidel", 3), ("jacobi", 1),
                                      ("jacobi", 2)])
def test_the_c_inner_loop_makes_the_same_run_as_the_python_loop(session, paper, master, M):
    """harness/engine/_cosim.c and the Python loop of CosimSession.run: identical records, bit for bit."""
    sc, runs = paper
    c, p = runs["attractor"]
    a = session.run(c, p, t_end=8.0, x0=sc.x0, master=master, comm_divisor=M, loop="python")
    assert session.last_timing["loop"] == "python"
    b = session.run(c, p, t_end=8.0, x0=sc.x0, master=master, comm_divisor=M, loop="compiled")
    assert session.last_timing["loop"] == "compiled"
    assert a.error is None and b.error is None
    for name in COLUMNS:
        assert np.array_equal(a[name], b[name], equal_nan=True), name
    assert session.last_timing["comm_steps"] == 800 * M


def test_the_c_inner_loop_stops_at_a_failing_call_as_the_python_loop(session, paper):
    sc, runs = paper
    c, p = runs["attractor"]
    p = dict(p, omega_max=0.5)
    a = session.run(c, p, t_end=5.0, x0=sc.x0, loop="python")
    b = session.run(c, p, t_end=5.0, x0=sc.x0, loop="compiled")
    assert a.error is not None and a.error == b.error
    assert len(a["time"]) == len(b["time"]) > 10
    for name in COLUMNS:
        assert np.array_equal(a[name], b[name], equal_nan=True), name
    with pytest.raises(ValueError, match="loop = 'fast'"):
        session.run(c, p, t_end=1.0, loop="fast")


def test_the_c_loop_names_its_phases_and_reads_the_plan_by_name(session, paper):
    """harness.engine._cosim exports its phases (no numbers in Python) and refuses a plan with a
    missing or short attribute, naming it, before any fmi2 call."""
    import harness.engine.master as hm
    cosim = pytest.importorskip("harness.engine._cosim")
    assert cosim.PHASES[cosim.PHASE_C_STEP] == ("controller", "fmi2DoStep", 0)
    assert cosim.PHASES[cosim.PHASE_P_GET] == ("plant", "fmi2GetReal", 1)
    assert cosim.PHASES[cosim.PHASE_RECORD_PLANT] is None
    assert len(cosim.PHASES) == cosim.PHASE_END
    sc, runs = paper
    c, p = runs["attractor"]
    exo = {"noise": None, "dext": None, "dvr": None}
    plan = hm._LoopPlan(session, 10, 1, 0.01, False, exo)
    session._initialise(p, c, 0.1)
    plan.bind()
    del plan.rec_tau
    with pytest.raises(TypeError, match="no attribute rec_tau"):
        cosim.advance(plan, 10)
    plan.rec_tau = np.zeros((5, 2))                   # 5 rows for 10 samples
    with pytest.raises(ValueError, match="plan.rec_tau has 10 items of 8 bytes; 20 items"):
        cosim.advance(plan, 10)
    plan.rec_tau = np.full((10, 2), np.nan)
    assert cosim.advance(plan, 10) == (10, 0, 0, -1)  # then it runs the ten samples
    assert np.isfinite(plan.rec_tau).all() and np.isfinite(plan.rec_c).all()
