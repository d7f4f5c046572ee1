"""elltio.export.plant.dynamics and elltio.export.plant.params: against Pinocchio, skew-symmetry, energy, parameters."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from elltio.export.plant.dynamics import (
    LegParameters,
    coriolis_matrix,
    forward_dynamics,
    gravity_vector,
    inverse_dynamics,
    kinetic_energy,
    mass_matrix,
    mass_matrix_dot,
    potential_energy,
)
from elltio.export.errors import InputError
from elltio.export.plant.params import TABLE1_BODY, body_parameters, leg_parameters, torque_limits

LEG = LegParameters(m1=2.748, m2=0.832, l1=0.4276, lc1=0.1878, lc2=0.131, I1=0.0456, I2=0.0101)


def pin_model(p: LegParameters) -> pin.Model:
    """The same 2R planar arm: joints about z, links hanging along -y at q = 0, gravity -y."""
    model = pin.Model()
    model.gravity.linear = np.array([0.0, -p.g, 0.0])
    j1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "knee")
    inertia1 = np.diag([1e-3, 1e-3, p.I1])  # only Izz matters in the plane
    model.appendBodyToJoint(j1, pin.Inertia(p.m1, np.array([0.0, -p.lc1, 0.0]), inertia1), pin.SE3.Identity())
    placement = pin.SE3(np.eye(3), np.array([0.0, -p.l1, 0.0]))
    j2 = model.addJoint(j1, pin.JointModelRZ(), placement, "ankle")
    inertia2 = np.diag([1e-3, 1e-3, p.I2])
    model.appendBodyToJoint(j2, pin.Inertia(p.m2, np.array([0.0, -p.lc2, 0.0]), inertia2), pin.SE3.Identity())
    return model


def random_states(n: int, seed: int = 4):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-math.pi, math.pi, (n, 2))
    qd = rng.uniform(-5.0, 5.0, (n, 2))
    qdd = rng.uniform(-20.0, 20.0, (n, 2))
    return q, qd, qdd


def test_against_pinocchio_1000_states():
    model = pin_model(LEG)
    data = model.createData()
    q, qd, qdd = random_states(1000)
    worst = {"M": 0.0, "nle": 0.0, "rnea": 0.0, "g": 0.0}
    for i in range(q.shape[0]):
        M_pin = pin.crba(model, data, q[i])
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        worst["M"] = max(worst["M"], np.max(np.abs(M_pin - mass_matrix(q[i], LEG))))
        nle = pin.nonLinearEffects(model, data, q[i], qd[i])
        ours = coriolis_matrix(q[i], qd[i], LEG) @ qd[i] + gravity_vector(q[i], LEG)
        worst["nle"] = max(worst["nle"], np.max(np.abs(nle - ours)))
        tau = pin.rnea(model, data, q[i], qd[i], qdd[i])
        worst["rnea"] = max(worst["rnea"], np.max(np.abs(tau - inverse_dynamics(q[i], qd[i], qdd[i], LEG))))
        g_pin = pin.computeGeneralizedGravity(model, data, q[i])
        worst["g"] = max(worst["g"], np.max(np.abs(g_pin - gravity_vector(q[i], LEG))))
    assert max(worst.values()) < 1e-10, worst


def test_forward_dynamics_matches_pinocchio_aba():
    model = pin_model(LEG)
    data = model.createData()
    q, qd, tau = random_states(200, seed=9)
    for i in range(q.shape[0]):
        a_pin = pin.aba(model, data, q[i], qd[i], tau[i])
        assert np.allclose(a_pin, forward_dynamics(q[i], qd[i], tau[i], LEG), atol=1e-9, rtol=0)


def test_mdot_minus_2c_is_skew_symmetric():
    q, qd, _ = random_states(1000, seed=11)
    for i in range(q.shape[0]):
        N = mass_matrix_dot(q[i], qd[i], LEG) - 2.0 * coriolis_matrix(q[i], qd[i], LEG)
        assert np.max(np.abs(N + N.T)) < 1e-12


def test_paper_c12_misprint_breaks_skew_symmetry():
    """The printed C12 = -h qd1 is not skew: the property test would catch it."""
    q, qd = np.array([0.3, -0.4]), np.array([0.7, 1.3])
    C = coriolis_matrix(q, qd, LEG)
    C_paper = C.copy()
    C_paper[0, 1] = -LEG.m2 * LEG.l1 * LEG.lc2 * math.sin(q[1]) * qd[0]
    N = mass_matrix_dot(q, qd, LEG) - 2.0 * C_paper
    assert np.max(np.abs(N + N.T)) > 1e-3


def test_mdot_is_the_time_derivative_of_m():
    q, qd = np.array([0.5, 0.2]), np.array([0.3, -1.1])
    h = 1e-6
    num = (mass_matrix(q + h * qd, LEG) - mass_matrix(q - h * qd, LEG)) / (2 * h)
    assert np.allclose(num, mass_matrix_dot(q, qd, LEG), atol=1e-8)


def test_gravity_is_gradient_of_potential_and_hanging_is_the_minimum():
    rng = np.random.default_rng(3)
    for q in rng.uniform(-2, 2, (50, 2)):
        h = 1e-6
        grad = [
            (potential_energy(q + h * e, LEG) - potential_energy(q - h * e, LEG)) / (2 * h) for e in np.eye(2)
        ]
        assert np.allclose(grad, gravity_vector(q, LEG), atol=1e-6)
    assert np.allclose(gravity_vector(np.zeros(2), LEG), 0.0)
    # extension (q1 > 0) lifts the leg: gravity pulls back (positive g1 opposes it)
    assert gravity_vector(np.array([0.5, 0.0]), LEG)[0] > 0


def test_passive_motion_conserves_energy():
    """Free swing (tau = 0) integrated finely keeps kinetic + potential energy constant."""
    q, qd = np.array([0.8, -0.3]), np.array([0.0, 0.5])
    e0 = kinetic_energy(q, qd, LEG) + potential_energy(q, LEG)
    dt = 1e-3
    for _ in range(1000):
        def f(x):
            return np.concatenate((x[2:], forward_dynamics(x[:2], x[2:], np.zeros(2), LEG)))
        x = np.concatenate((q, qd))
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        q, qd = x[:2], x[2:]
    e1 = kinetic_energy(q, qd, LEG) + potential_energy(q, LEG)
    assert abs(e1 - e0) < 1e-9


def test_leg_parameters_table1():
    leg = leg_parameters()
    # shank: 4.6 % of 38 kg + 1.0 kg exoskeleton link; foot: 1.4 % + 0.3 kg
    assert leg.m1 == pytest.approx(0.046 * 38 + 1.0)
    assert leg.m2 == pytest.approx(0.014 * 38 + 0.3)
    assert leg.l1 == pytest.approx(0.490 - 0.039 * 1.6)
    ms = 0.046 * 38
    lc1 = (ms * 0.433 * leg.l1 + 1.0 * 0.45 * leg.l1) / leg.m1
    assert leg.lc1 == pytest.approx(lc1)
    i1 = ms * (0.302 * leg.l1) ** 2 + ms * (0.433 * leg.l1 - lc1) ** 2
    i1 += 1.0 * (0.30 * leg.l1) ** 2 + 1.0 * (0.45 * leg.l1 - lc1) ** 2
    assert leg.I1 == pytest.approx(i1)
    assert leg.lc2 == pytest.approx(0.5 * 0.262)  # both foot parts have their CoM at half the length


def test_torque_limits_from_sea_reduced_model():
    leg = leg_parameters()
    knee, ankle = torque_limits(leg)
    assert knee == pytest.approx(250.0 * leg.m1 / (leg.m1 + 0.08) * 0.075 * math.cos(math.radians(15.0)))
    assert ankle == pytest.approx(200.0 * leg.m2 / (leg.m2 + 0.08) * 0.05)
    # holding the extended leg at 60 deg needs well under the knee limit
    assert gravity_vector(np.radians([60.0, 0.0]), leg)[0] < 0.6 * knee


def test_body_parameters_refuse_implausible_values():
    assert body_parameters(None) == TABLE1_BODY
    with pytest.raises(InputError, match="height_m"):
        body_parameters({"height_m": 1600})  # millimetres
    with pytest.raises(InputError, match="mass_kg"):
        body_parameters({"mass_kg": "heavy"})


def test_leg_parameters_validate():
    with pytest.raises(ValueError, match="m1"):
        LegParameters(m1=-1.0, m2=1.0, l1=0.4, lc1=0.2, lc2=0.1, I1=0.01, I2=0.01)
