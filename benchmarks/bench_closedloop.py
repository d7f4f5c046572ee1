"""Closed-loop simulation speed: numba kernel vs a plain-Python float loop vs MuJoCo.

Exercise 1 (500 s at 1 kHz = 500k control steps), the paper's adaptive PD controller
on the 2-DOF knee/ankle model, default gains (data/controller.toml), RK4 plant.

- numba: :func:`elltio.export.control.closedloop.simulate_batch`, cold (a fresh interpreter:
  import + first call, numba's on-disk cache on) and warm (best of 3);
- plain Python: the same controller and RK4 in Python floats (``math``), run on a
  shorter span and extrapolated to 500 s (stated in the table);
- MuJoCo: the same 2-link model as MJCF (hinges, RK4 integrator, 1 ms step), stepped
  from a Python loop with the controller in Python, shorter span, extrapolated;
- Monte-Carlo: 100 patients x 500 s in one parallel numba batch on the available cores.

Usage: ``python benchmarks/bench_closedloop.py [--span-s 20]``.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from elltio.capture.config import load_config  # noqa: E402
from elltio.export.control.closedloop import Plant, gains_from_config, initial_estimate, simulate_batch  # noqa: E402
from elltio.export.plant.params import leg_parameters, torque_limits  # noqa: E402
from elltio.export.control.scenarios import monte_carlo_patients  # noqa: E402
from elltio.fitting.model import PAPER_EXERCISES, evaluate  # noqa: E402

DURATION = 500.0
RATE = 1000.0
LIMITS = np.radians([[0.0, 60.0], [-14.0, 2.0]])


def reference(n: int):
    t = np.arange(n) / RATE
    r = [evaluate(t, PAPER_EXERCISES["exercise1"][j]) for j in ("knee", "ankle")]
    return tuple(np.ascontiguousarray(np.stack([r[0][i], r[1][i]], axis=1)) for i in range(3))


def setup():
    cfg = load_config()
    gains = gains_from_config(cfg["controller"])
    leg = leg_parameters()
    theta0 = initial_estimate(leg, gains, cfg["controller"])
    return cfg, gains, leg, theta0


def numba_run(ref, gains, leg, theta0, plants=None):
    plants = plants or [Plant.constant(leg, torque_limits(leg))]
    return simulate_batch(*ref, plants, gains, theta0, limits=LIMITS)


def _controller_py(k, q1, q2, w1, w2, th, ref, kp, kv, lam, gam, l1, g, dt, tmax):
    """One sample of the controller in Python floats; updates th in place, returns tau."""
    r, rd, rdd = ref
    e1, e2 = r[k][0] - q1, r[k][1] - q2
    ed1, ed2 = rd[k][0] - w1, rd[k][1] - w2
    v1, v2 = rd[k][0] + lam[0] * e1, rd[k][1] + lam[1] * e2
    u1, u2 = rdd[k][0] + lam[0] * ed1, rdd[k][1] + lam[1] * ed2
    s1v, s2v = ed1 + lam[0] * e1, ed2 + lam[1] * e2
    s1, s2, c2, s12 = math.sin(q1), math.sin(q2), math.cos(q2), math.sin(q1 + q2)
    uu = u1 + u2
    y13 = l1 * c2 * (2 * u1 + u2) - l1 * s2 * (w2 * v1 + (w1 + w2) * v2) + g * s12
    y23 = l1 * c2 * u1 + l1 * s2 * w1 * v1 + g * s12
    Y0 = (u1, uu, y13, g * s1)
    Y1 = (0.0, uu, y23, 0.0)
    t1 = kp[0] * e1 + kv[0] * ed1 + sum(Y0[i] * th[i] for i in range(4))
    t2 = kp[1] * e2 + kv[1] * ed2 + sum(Y1[i] * th[i] for i in range(4))
    for i in range(4):
        th[i] += dt * gam[i] * (Y0[i] * s1v + Y1[i] * s2v)
    return min(max(t1, -tmax[0]), tmax[0]), min(max(t2, -tmax[1]), tmax[1])


def python_run(ref, gains, leg, theta0, n):
    """The same sampled-data loop in plain Python floats (RK4, libm trig in every stage)."""
    r, rd, rdd = (a[:n].tolist() for a in ref)
    kp, kv = np.diag(gains.Kp).tolist(), np.diag(gains.Kv).tolist()
    lam = [kp[0] / kv[0], kp[1] / kv[1]]
    gam = list(gains.gamma)
    p = leg
    cc = p.I2 + p.m2 * p.lc2**2
    a = p.I1 + p.m1 * p.lc1**2 + p.m2 * p.l1**2 + cc
    b = p.m2 * p.l1 * p.lc2
    gk1, gk2 = (p.m1 * p.lc1 + p.m2 * p.l1) * p.g, p.m2 * p.lc2 * p.g
    tmax = torque_limits(leg)
    dt = 1.0 / RATE

    def acc(q1, q2, w1, w2, t1, t2):
        s1, s2, c2, s12 = math.sin(q1), math.sin(q2), math.cos(q2), math.sin(q1 + q2)
        m11, m12 = a + 2 * b * c2, cc + b * c2
        h = b * s2
        r1 = t1 + h * (2 * w1 * w2 + w2 * w2) - gk1 * s1 - gk2 * s12
        r2 = t2 - h * w1 * w1 - gk2 * s12
        det = m11 * cc - m12 * m12
        return (cc * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    q1, q2, w1, w2 = r[0][0], r[0][1], rd[0][0], rd[0][1]
    th = list(theta0)
    out = np.zeros((n, 2))
    for k in range(n):
        out[k] = q1, q2
        t1, t2 = _controller_py(k, q1, q2, w1, w2, th, (r, rd, rdd), kp, kv, lam, gam, p.l1, p.g, dt, tmax)
        hh = dt / 2
        k1 = acc(q1, q2, w1, w2, t1, t2)
        k2 = acc(q1 + hh * w1, q2 + hh * w2, w1 + hh * k1[0], w2 + hh * k1[1], t1, t2)
        k3 = acc(q1 + hh * (w1 + hh * k1[0]), q2 + hh * (w2 + hh * k1[1]), w1 + hh * k2[0], w2 + hh * k2[1], t1, t2)
        k4 = acc(q1 + dt * (w1 + hh * k2[0]), q2 + dt * (w2 + hh * k2[1]), w1 + dt * k3[0], w2 + dt * k3[1], t1, t2)
        q1 += dt * (w1 + dt / 6 * (k1[0] + k2[0] + k3[0]))
        q2 += dt * (w2 + dt / 6 * (k1[1] + k2[1] + k3[1]))
        w1 += dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        w2 += dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return out


def mujoco_xml(p) -> str:
    """Two hinges about y, links hanging along -z at q = 0, gravity -z, RK4, 1 ms, no contacts."""
    return f"""
<mujoco model="leg2r">
  <option timestep="{1.0 / RATE}" integrator="RK4" gravity="0 0 -{p.g}"/>
  <worldbody>
    <body name="shank">
      <joint name="knee" type="hinge" axis="0 1 0"/>
      <inertial pos="0 0 -{p.lc1}" mass="{p.m1}" diaginertia="{p.I1} {p.I1} 1e-5"/>
      <body name="foot" pos="0 0 -{p.l1}">
        <joint name="ankle" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 -{p.lc2}" mass="{p.m2}" diaginertia="{p.I2} {p.I2} 1e-5"/>
      </body>
    </body>
  </worldbody>
</mujoco>"""


def mujoco_run(ref, gains, leg, theta0, n):
    import mujoco

    model = mujoco.MjModel.from_xml_string(mujoco_xml(leg))
    data = mujoco.MjData(model)
    r, rd, rdd = (x[:n].tolist() for x in ref)
    kp, kv = np.diag(gains.Kp).tolist(), np.diag(gains.Kv).tolist()
    lam = [kp[0] / kv[0], kp[1] / kv[1]]
    gam, th, tmax = list(gains.gamma), list(theta0), torque_limits(leg)
    data.qpos[:] = r[0]
    data.qvel[:] = rd[0]
    out = np.zeros((n, 2))
    for k in range(n):
        q1, q2 = float(data.qpos[0]), float(data.qpos[1])
        w1, w2 = float(data.qvel[0]), float(data.qvel[1])
        out[k] = q1, q2
        t1, t2 = _controller_py(k, q1, q2, w1, w2, th, (r, rd, rdd), kp, kv, lam, gam, leg.l1, leg.g, 1 / RATE, tmax)
        data.qfrc_applied[0], data.qfrc_applied[1] = t1, t2
        mujoco.mj_step(model, data)
    return out


def cold_numba() -> float:
    """Import + first 500 s simulation in a fresh interpreter (numba cache on disk)."""
    code = (
        "import time; t0 = time.perf_counter(); import sys; sys.path.insert(0, %r);"
        "import benchmarks.bench_closedloop as b; c, g, l, th = b.setup(); ref = b.reference(%d);"
        "t1 = time.perf_counter(); b.numba_run(ref, g, l, th); t2 = time.perf_counter();"
        "print(t2 - t1, t2 - t0)" % (str(ROOT), int(DURATION * RATE))
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    first_call, total = (float(x) for x in out.stdout.split())
    return first_call, total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--span-s", type=float, default=20.0, help="simulated span of the Python and MuJoCo loops")
    ap.add_argument("--patients", type=int, default=100)
    args = ap.parse_args()
    cfg, gains, leg, theta0 = setup()
    n = int(DURATION * RATE)
    ref = reference(n)
    rows = []
    first, total = cold_numba()
    rows.append(("numba, cold first call (cache on)", DURATION, first, None, f"interpreter + import + call {total:.2f} s"))
    numba_run(ref, gains, leg, theta0)
    warm, warm_cpu = _timed_best(lambda: numba_run(ref, gains, leg, theta0), 5)
    rows.append(("numba, warm (best of 5)", DURATION, warm, warm_cpu, ""))
    m = int(args.span_s * RATE)
    short = tuple(x[:m] for x in ref)
    res_short = simulate_batch(*short, [Plant.constant(leg, torque_limits(leg))], gains, theta0, limits=LIMITS, log_every=1)
    q_numba = res_short.logs["q"][0]
    t_py = _timed(lambda: _store("py", python_run(ref, gains, leg, theta0, m)))
    dev_py = np.max(np.abs(_STORE["py"] - q_numba))
    rows.append((f"plain Python floats ({args.span_s:g} s run, extrapolated)", args.span_s, t_py, _CPU[-1],
                 f"max |q - q_numba| {dev_py:.1e} rad"))
    t_mj = _timed(lambda: _store("mj", mujoco_run(ref, gains, leg, theta0, m)))
    dev_mj = np.max(np.abs(_STORE["mj"] - q_numba))
    rows.append((f"MuJoCo + Python controller ({args.span_s:g} s run, extrapolated)", args.span_s, t_mj, _CPU[-1],
                 f"max |q - q_numba| {dev_mj:.1e} rad"))
    load = os.getloadavg()[0]
    print(f"Exercise 1, {DURATION:g} s at {RATE:g} Hz ({n} control steps), one session; load average {load:.1f}")
    print(f"{'simulation':58} {'wall for 500 s':>15} {'x real time':>12} {'x RT (CPU time)':>16}  note")
    for name, span, sec, cpu, note in rows:
        t500 = sec * DURATION / span
        cpu_rt = f"{DURATION / (cpu * DURATION / span):16.0f}" if cpu else f"{'':16}"
        print(f"{name:58} {t500:13.3f} s {DURATION / t500:12.0f} {cpu_rt}  {note}")
    plants, _ = monte_carlo_patients(None, cfg["exoskeleton"], {"patients": args.patients, "seed": 1})
    numba_run(short, gains, leg, theta0, plants[:2])
    t_mc = _timed(lambda: numba_run(ref, gains, leg, theta0, plants))
    cores = len(os.sched_getaffinity(0))
    print(f"\nMonte-Carlo: {args.patients} patients x {DURATION:g} s on {cores} cores (numba prange): "
          f"{t_mc:.2f} s ({args.patients * DURATION / t_mc:.0f} x real time in total)")


_STORE: dict[str, np.ndarray] = {}


def _store(key: str, value: np.ndarray) -> None:
    _STORE[key] = value


def _timed(fn) -> float:
    """Wall time of ``fn()``; the CPU time of the same call is kept in ``_CPU[-1]``."""
    c0, t0 = time.process_time(), time.perf_counter()
    fn()
    _CPU.append(time.process_time() - c0)
    return time.perf_counter() - t0


_CPU: list[float] = []


def _timed_best(fn, repeats: int) -> tuple[float, float]:
    runs = [(_timed(fn), _CPU[-1]) for _ in range(repeats)]
    return min(r[0] for r in runs), min(r[1] for r in runs)


if __name__ == "__main__":
    main()
