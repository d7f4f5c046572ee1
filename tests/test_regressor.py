"""elltio.export.plant.regressor: Y theta = M u + C v + g for independent u, v; identifiability."""

from __future__ import annotations

import math

import numpy as np
import pytest

from elltio.export.control.controller import regressor_kernel
from elltio.export.plant.dynamics import LegParameters, coriolis_matrix, gravity_vector, mass_matrix
from elltio.export.plant.regressor import (
    PARAMETER_NAMES,
    paper_to_base,
    regressor,
    regressor_base,
    regressor_paper,
    theta_base,
    theta_of,
    theta_paper,
)
from elltio.fitting.model import PAPER_EXERCISES, evaluate

LEG = LegParameters(m1=2.748, m2=0.832, l1=0.4276, lc1=0.1878, lc2=0.131, I1=0.0456, I2=0.0101)


def _states(n: int, seed: int):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-3, 3, (n, 2)), rng.uniform(-4, 4, (n, 2)),
            rng.uniform(-30, 30, (n, 2)), rng.uniform(-4, 4, (n, 2)))


def _rhs(q, qd, u, v, p):
    return mass_matrix(q, p) @ u + coriolis_matrix(q, qd, p) @ v + gravity_vector(q, p)


@pytest.mark.parametrize("kind", ["base", "paper"])
def test_identity_for_independent_u_v(kind):
    q, qd, u, v = _states(1000, seed=1)
    theta = theta_of(LEG, kind)
    for i in range(q.shape[0]):
        Y = regressor(q[i], qd[i], u[i], v[i], LEG.l1, LEG.g, kind=kind)
        assert np.allclose(Y @ theta, _rhs(q[i], qd[i], u[i], v[i], LEG), atol=1e-11, rtol=0)


def test_identity_holds_for_random_legs():
    rng = np.random.default_rng(7)
    q, qd, u, v = _states(200, seed=2)
    for i in range(q.shape[0]):
        p = LegParameters(*rng.uniform(0.1, 3.0, 2), *rng.uniform(0.05, 0.6, 3), *rng.uniform(0.001, 0.1, 2))
        for kind in ("base", "paper"):
            Y = regressor(q[i], qd[i], u[i], v[i], p.l1, p.g, kind=kind)
            assert np.allclose(Y @ theta_of(p, kind), _rhs(q[i], qd[i], u[i], v[i], p), atol=1e-10)


def test_paper_phi13_as_printed_fails_the_identity():
    """The paper prints phi13's first term as 2 l1 cos(q2) u2: with it the identity breaks."""
    q, qd, u, v = np.array([0.3, -0.2]), np.array([0.5, 0.4]), np.array([2.0, -1.0]), np.array([0.3, 0.1])
    Y = regressor_paper(q, qd, u, v, LEG.l1, LEG.g)
    Y[0, 2] += 2 * LEG.l1 * math.cos(q[1]) * (u[1] - u[0])
    assert not np.allclose(Y @ theta_paper(LEG), _rhs(q, qd, u, v, LEG), atol=1e-6)


def test_paper_set_maps_to_base_set():
    assert np.allclose(paper_to_base(theta_paper(LEG), LEG.l1), theta_base(LEG))


def _stacked(kind: str) -> np.ndarray:
    t = np.arange(0.0, 30.0, 0.05)
    refs = [evaluate(t, PAPER_EXERCISES["exercise2"][j]) for j in ("knee", "ankle")]
    q, qd, qdd = (np.stack([refs[0][k], refs[1][k]], axis=1) for k in range(3))
    return np.vstack([regressor(q[i], qd[i], qdd[i], qd[i], LEG.l1, kind=kind) for i in range(t.size)])


def test_stacked_regressor_ranks():
    """Along a trajectory: the base set has full rank 4, the paper's seven only rank 4 too."""
    base = _stacked("base")
    assert np.linalg.matrix_rank(base) == 4
    s = np.linalg.svd(base, compute_uv=False)
    assert s[-1] / s[0] > 1e-6  # well conditioned enough to identify
    paper = _stacked("paper")
    assert paper.shape[1] == 7 and np.linalg.matrix_rank(paper) == 4


def test_paper_null_directions_do_not_change_the_torque():
    """Three directions of the paper's theta leave Y theta unchanged: they are not identifiable."""
    paper = _stacked("paper")
    _, s, vt = np.linalg.svd(paper)
    null = vt[4:]
    assert null.shape == (3, 7)
    assert np.max(np.abs(paper @ null.T)) < 1e-9 * s[0]


@pytest.mark.parametrize("kind,code", [("base", 0), ("paper", 1)])
def test_kernel_regressor_matches(kind, code):
    q, qd, u, v = _states(200, seed=5)
    for i in range(q.shape[0]):
        ours = regressor(q[i], qd[i], u[i], v[i], LEG.l1, LEG.g, kind=kind)
        kern = regressor_kernel(q[i], qd[i], u[i], v[i], LEG.l1, LEG.g, code)
        assert np.allclose(ours, kern, atol=1e-12)


def test_names_and_unknown_kind():
    assert len(PARAMETER_NAMES["base"]) == 4 and len(PARAMETER_NAMES["paper"]) == 7
    assert regressor_base(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), 0.4, 9.81).shape == (2, 4)
    with pytest.raises(ValueError, match="kind"):
        regressor(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), 0.4, kind="full")
