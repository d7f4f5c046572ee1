"""elltio.export.control.closedloop / elltio.export.control.controller: the kernel's plant, tracking, Lyapunov function, mass change."""

from __future__ import annotations

import math

import numpy as np
import pytest

from elltio.capture.config import load_config
from elltio.export.control import controller as K
from elltio.export.control.closedloop import Plant, gains_from_config, initial_estimate, simulate_batch, simulate_continuous
from elltio.export.plant.dynamics import forward_dynamics
from elltio.export.plant.params import leg_parameters, torque_limits
from elltio.fitting.model import PAPER_EXERCISES, evaluate

CFG = load_config()
GAINS = gains_from_config(CFG["controller"])
LEG = leg_parameters()
TAU = torque_limits(LEG)
LIMITS = np.radians([[0.0, 60.0], [-14.0, 2.0]])
THETA0 = initial_estimate(LEG, GAINS, CFG["controller"])


def reference(t: np.ndarray, exercise: str = "exercise2"):
    r = [evaluate(t, PAPER_EXERCISES[exercise][j]) for j in ("knee", "ankle")]
    return tuple(np.stack([r[0][i], r[1][i]], axis=1) for i in range(3))


@pytest.fixture(scope="module")
def exercise2():
    t = np.arange(100_000) * 1e-3
    return t, reference(t)


def test_kernel_plant_matches_dynamics():
    rng = np.random.default_rng(0)
    pp = LEG.as_array()
    for _ in range(300):
        q, qd, tau = rng.uniform(-3, 3, 2), rng.uniform(-5, 5, 2), rng.uniform(-20, 20, 2)
        assert np.allclose(K.plant_accel(q, qd, tau, pp), forward_dynamics(q, qd, tau, LEG), atol=1e-10)


def test_lambda_is_kv_inverse_kp():
    assert np.allclose(GAINS.Kv @ GAINS.Lam, GAINS.Kp)


def test_exercise2_regression(exercise2):
    """Nominal patient, default gains (data/controller.toml), theta_hat(0) = half the truth.

    Measured when the gains were chosen: RMS after 20 s 4.05e-4 deg (knee) and
    3.30e-4 deg (ankle); maximum error 0.128 / 0.102 deg during the first seconds.
    """
    _, (q, qd, qdd) = exercise2
    res = simulate_batch(q, qd, qdd, [Plant.constant(LEG, TAU)], GAINS, THETA0, limits=LIMITS, skip_s=20.0)
    st = res.stats[0]
    rms = np.degrees(np.sqrt(st["sse"] / st["n_after"]))
    assert rms == pytest.approx([4.05e-4, 3.30e-4], rel=0.05)
    assert np.all(rms < 0.002)  # the prototype's figure
    mx = np.degrees(st["max_err"])
    assert mx == pytest.approx([0.128, 0.102], rel=0.05)
    assert st["finite"] and np.all(st["n_sat"] == 0)
    # last sample where a base estimate is off by more than 5 %: the knee's gravity
    # combination settles in about 6 s, the foot's m2 lc2 in about 67 s (measured)
    last_off = res.seg_stats[0, 0]["theta_last_off"]
    assert last_off[3] < 10_000 and last_off[2] < 80_000


def test_exercise2_with_the_papers_seven_parameters(exercise2):
    """The paper's set tracks, but three directions of theta_hat never move: m2 is not estimated.

    For n with Y n = 0 at every state (columns 4 = 6, 5 = 7, 1 = l1^2 col4 + l1 col2),
    n^T Gamma^-1 theta_hat' = (Y n)^T s = 0, so n^T Gamma^-1 theta_hat stays at its start.
    """
    _, (q, qd, qdd) = exercise2
    gains = gains_from_config({**CFG["controller"], "regressor": "paper"})
    theta0 = initial_estimate(LEG, gains, CFG["controller"])
    res = simulate_batch(q, qd, qdd, [Plant.constant(LEG, TAU)], gains, theta0, limits=LIMITS,
                         skip_s=20.0, log_every=1000)
    st = res.stats[0]
    rms = np.degrees(np.sqrt(st["sse"] / st["n_after"]))
    assert st["finite"] and np.all(rms < 0.01)
    l1 = LEG.l1
    null = np.array([[0, 0, 0, 1, 0, -1, 0], [0, 0, 0, 0, 1, 0, -1], [1, -l1, 0, -l1**2, 0, 0, 0]], float)
    drift = (res.logs["theta_hat"][0] - theta0) / gains.gamma @ null.T
    assert np.max(np.abs(drift)) < 1e-9
    final_m2 = res.logs["theta_hat"][0][-1, 0]
    assert abs(final_m2 - LEG.m2) > 0.1  # the individual mass stays wrong


def test_lyapunov_non_increasing_in_continuous_time():
    """The ideal loop (controller in every RK4 stage, no sampling, no clipping): V never rises.

    Also checks the energy balance V(t) - V(0) = integral of the analytic
    dV/dt = -ed^T Kv ed - e^T Lam^T Kv Lam e (eq. 33) along the motion.
    """
    dt = 2e-4
    t, V, Vdot, X = simulate_continuous(reference, 20.0, dt, LEG, GAINS, THETA0)
    dV = np.diff(V)
    assert V[-1] < 0.01 * V[0]
    assert np.max(dV) <= 0.0
    integral = np.concatenate(([0.0], np.cumsum(0.5 * (Vdot[1:] + Vdot[:-1]) * dt)))
    assert np.max(np.abs(V - V[0] - integral)) < 1e-6 * V[0]
    assert np.all(np.isfinite(X))


def test_sampled_data_lyapunov_increases_are_tiny(exercise2):
    """At 1 kHz (ZOH, Euler adaptation) V may rise between samples: by < 1e-7 of V(0) here."""
    _, (q, qd, qdd) = exercise2
    res = simulate_batch(q, qd, qdd, [Plant.constant(LEG, TAU)], GAINS, THETA0, limits=LIMITS)
    st = res.stats[0]
    assert st["v_worst_inc"] < 1e-7 * st["v0"]
    assert st["v_end"] < 0.01 * st["v0"]


def test_mass_change_reconverges(exercise2):
    _, (q, qd, qdd) = exercise2
    q, qd, qdd = q[:60_000], qd[:60_000], qdd[:60_000]
    plants = [Plant(((0.0, LEG), (30.0, LEG.with_(m1=LEG.m1 + d))), TAU) for d in (1.0, -1.0)]
    tol = math.radians(0.01)
    res = simulate_batch(q, qd, qdd, plants, GAINS, THETA0, limits=LIMITS, tol_err=tol, log_every=10)
    for s in range(2):
        last = res.seg_stats[s, 1]["last_exceed"]
        assert 30_000 <= last < 33_000  # the change disturbs, then the error returns within 0.01 deg in < 3 s
        err = np.abs(res.logs["error"][s])
        assert np.max(err[3300:]) < tol  # and stays there to the end
        # the gravity combination re-converges to its new value
        assert res.seg_stats[s, 1]["theta_last_off"][3] < 45_000
    assert res.thetas_true[0, 1, 3] > res.thetas_true[0, 0, 3]


def test_torque_saturation_is_applied():
    t = np.arange(5000) * 1e-3
    q, qd, qdd = reference(t)
    res = simulate_batch(q, qd, qdd, [Plant.constant(LEG, (3.0, 0.2))], GAINS, THETA0, limits=LIMITS, log_every=1)
    st = res.stats[0]
    assert st["n_sat"][0] > 0 and st["peak_tau"][0] <= 3.0 + 1e-12
    assert st["peak_tau_raw"][0] > 3.0
    assert np.max(np.abs(res.logs["tau"][0][:, 1])) <= 0.2 + 1e-12


def _bench_module():
    """benchmarks/bench_closedloop.py: its plain-Python float loop is the kernel's reference."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_closedloop.py"
    spec = importlib.util.spec_from_file_location("bench_closedloop", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("tau_max", [None, (3.0, 0.2)], ids=["free", "saturated"])
def test_the_kernel_follows_the_plain_python_loop_to_1e12(tau_max, monkeypatch):
    """The split kernel (control law, RK4 step, statistics) against the same loop in Python
    floats: the trajectory, and the statistics recomputed from it, agree to ~1e-12."""
    bench = _bench_module()
    n = 3000
    ref = bench.reference(n)
    limits = torque_limits(LEG) if tau_max is None else tau_max
    monkeypatch.setattr(bench, "torque_limits", lambda _leg: limits)
    q_py = bench.python_run(ref, GAINS, LEG, THETA0, n)
    res = simulate_batch(*ref, [Plant.constant(LEG, limits)], GAINS, THETA0, limits=bench.LIMITS, skip_s=1.0,
                         log_every=1)
    assert np.max(np.abs(res.logs["q"][0] - q_py)) < 1e-12
    st = res.stats[0]
    err = ref[0] - q_py
    assert np.allclose(st["max_err"], np.max(np.abs(err), axis=0), rtol=0, atol=1e-12)
    assert np.allclose(st["sse"], np.sum(err[1000:] ** 2, axis=0), rtol=1e-9, atol=0)
    assert st["n_after"] == n - 1000 and st["finite"]
    assert (np.any(st["n_sat"] > 0)) == (tau_max is not None)
    assert np.all(np.abs(res.logs["tau"][0]) <= np.asarray(limits) + 1e-12)
