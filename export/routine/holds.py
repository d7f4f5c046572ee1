"""Hold levels of an exported routine: where the joint is held at its comfort limits."""

from __future__ import annotations

import math

from elltio.export.routine.exercise import RoutineJoint
from elltio.export.routine.motion import MotionLimits

#: Evaluate the settled form this far out (s): exp(-0.02 t^2) underflows to 0 there.
SETTLED_AT_S = 4000.0


def _settled_range(p: RoutineJoint) -> tuple[float, float]:
    """Lowest and highest angle of the unsaturated settled trajectory, B -+ |C|."""
    return p.B - abs(p.C), p.B + abs(p.C)


def hold_levels(params: dict[str, RoutineJoint], limits: MotionLimits
                ) -> tuple[dict[str, RoutineJoint], list[str]]:
    """Place a hold at its comfort limit ``hold_margin`` inside it; returns params and notes.

    The paper holds the ankle at 2 deg, exactly its comfort limit: the closed loop's tracking
    error (about 0.06 deg after the verification's sudden 1 kg mass change) then takes the
    simulated joint past the limit. A fitted hold level counts as "at the limit" when it is
    within ``hold_margin`` inside or ``hold_snap`` beyond it (fitting noise: a synthetic
    demonstration of exercise 1 fits the ankle's hold at 2.007 deg). An end with no fitted
    hold whose settled swing passes the limit by at most ``comfort_snap`` is the therapist
    touching the limit (noise and drift hide a hold of a few degrees from the fit): it gets
    a hold there too, as the paper's trajectories are saturated at the comfort limits. A
    hold or a swing further beyond is left as fitted, for the gate to refuse: an unsafe fit
    is never made safe quietly. Every move is listed in the notes (and in ``trajectory.json``).
    """
    out, notes = {}, []
    m, snap = limits.hold_margin, limits.hold_snap
    for joint, p in params.items():
        lim = limits.joints[joint]
        changes: dict[str, float] = {}
        if p.sat_high is not None and lim.q_max - m < p.sat_high <= lim.q_max + snap:
            changes["sat_high"] = lim.q_max - m
        if p.sat_low is not None and lim.q_min - snap <= p.sat_low < lim.q_min + m:
            changes["sat_low"] = lim.q_min + m
        for key, value in changes.items():
            notes.append(f"{joint} {key} {math.degrees(getattr(p, key)):.3f} deg placed at "
                         f"{math.degrees(value):.3f} deg, {math.degrees(m):g} deg inside the comfort limit")
        low, high = _settled_range(p)
        if p.sat_high is None and lim.q_max < high <= lim.q_max + limits.comfort_snap:
            changes["sat_high"] = lim.q_max - m
            notes.append(f"{joint} swings to {math.degrees(high):.3f} deg with no fitted hold: held at "
                         f"{math.degrees(lim.q_max - m):.3f} deg, {math.degrees(m):g} deg inside the comfort limit")
        if p.sat_low is None and lim.q_min - limits.comfort_snap <= low < lim.q_min:
            changes["sat_low"] = lim.q_min + m
            notes.append(f"{joint} swings to {math.degrees(low):.3f} deg with no fitted hold: held at "
                         f"{math.degrees(lim.q_min + m):.3f} deg, {math.degrees(m):g} deg inside the comfort limit")
        out[joint] = p.with_(**changes) if changes else p
    return out, notes
