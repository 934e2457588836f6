"""Theorem 2 with the peer's wrench later than the own one (controllers/peer_delay.py): the
general map reduces to Theorem 2 for p = 0, to the two scalar recursions for the kappa form,
and its kappa* takes the closed forms of those recursions."""

import math

import numpy as np
import pytest

from controllers.peer_delay import (peer_delay_diagonal_bound, peer_delay_kappa_bound,
                                    theorem2_delayed_matrix, theorem2_delayed_radius)
from controllers.rigid_theory import (delay_loop_radius, diagonal_bound, diagonal_impedance,
                                      kappa_bound, theorem2_loop_gain)
from plant import layout
from plant.puma560 import PAPER_D_BAR, Puma560

D_BAR = np.array(PAPER_D_BAR)


def _arms():
    """Two PUMAs of the dual-arm layout (plant/layout.py) at their seed configurations: J_i
    and p_i from the end effector to the rod's centre (eq. 16)."""
    out = []
    obj = layout.OBJECT_POSE_41[:3]
    for base, q in ((layout.BASE1, layout.Q1_SEED), (layout.BASE2, layout.Q2_SEED)):
        arm = Puma560(base=base, tool=layout.GRASP_TOOL, friction=False)
        out.append((arm.jacobian(q), obj - arm.fkine(q)[:3, 3]))
    return out


def _kappa_M(J, kappa):
    Ji = np.linalg.inv(J)
    return kappa * Ji.T @ np.diag(D_BAR) @ Ji


def test_no_peer_delay_is_theorem_2():
    (J1, p1), (J2, p2) = _arms()
    M = diagonal_impedance((36.0, 1.3))
    G = theorem2_loop_gain(J1, J2, D_BAR, D_BAR, M, M, p1, p2)
    for e in (0, 1, 2):
        want = max(delay_loop_radius(g, e) for g in np.linalg.eigvals(G))
        got = theorem2_delayed_radius(J1, J2, D_BAR, D_BAR, M, M, p1, p2, e, 0)
        assert got == pytest.approx(want, rel=1e-9)
    assert peer_delay_diagonal_bound(J1, J2, D_BAR, D_BAR, (36.0, 1.3), p1, p2, 1, 0) == \
        pytest.approx(diagonal_bound(J1, D_BAR, (36.0, 1.3), 1, J2=J2, D_bar2=D_BAR, p1=p1, p2=p2),
                      rel=1e-5)


def test_the_clamp_keeps_six_eigenvalues_at_one_for_every_delay():
    (J1, p1), (J2, p2) = _arms()
    M = diagonal_impedance((36.0, 1.3))
    for e, p in ((0, 0), (1, 1), (0, 2), (2, 1)):
        ev = np.linalg.eigvals(theorem2_delayed_matrix(J1, J2, D_BAR, D_BAR, M, M, p1, p2, e, p))
        assert ev.size == 12 * (e + p + 1)
        assert np.sum(np.abs(ev - 1.0) < 1e-6) == 6


@pytest.mark.parametrize("e,p", [(0, 1), (1, 1), (1, 2), (0, 3)])
def test_kappa_form_is_the_two_scalar_recursions(e, p):
    """With M_i = kappa J_i^-T D_bar J_i^-1 the 12 (e+p+1) eigenvalues are the roots of
    z^(e+p+1) - z^(e+p) + g/2 (z^p + 1) (internal) and of the same with (z^p - 1) (sum)."""
    (J1, p1), (J2, p2) = _arms()
    kappa = 1.7
    g = 1.0 / kappa
    D = e + p
    internal = np.zeros(D + 2)
    internal[:2] = 1.0, -1.0
    internal[D + 1 - p] += g / 2
    internal[D + 1] += g / 2
    total = internal.copy()
    total[D + 1] -= g
    want = np.sort_complex(np.r_[np.tile(np.roots(internal), 6), np.tile(np.roots(total), 6)])
    got = np.sort_complex(np.linalg.eigvals(theorem2_delayed_matrix(
        J1, J2, D_BAR, D_BAR, _kappa_M(J1, kappa), _kappa_M(J2, kappa), p1, p2, e, p)))
    assert np.allclose(np.abs(got), np.abs(want), atol=1e-6)


def test_kappa_bounds_take_their_closed_forms():
    assert peer_delay_kappa_bound(0, 0) == pytest.approx(kappa_bound(0), rel=1e-8)
    assert peer_delay_kappa_bound(1, 0) == pytest.approx(kappa_bound(1), rel=1e-8)
    assert peer_delay_kappa_bound(2, 0) == pytest.approx(kappa_bound(2), rel=1e-8)
    # a Jacobi master: e = p = 1; with a one-sample link as well: p = 2
    assert peer_delay_kappa_bound(1, 1) == pytest.approx((1.0 + math.sqrt(2.0)) / 2.0, rel=1e-8)
    assert peer_delay_kappa_bound(1, 2) == pytest.approx((3.0 + math.sqrt(5.0)) / 4.0, rel=1e-8)
    # the link delay alone, rifi's feedthrough order (dual_arm_step_delay): no change
    assert peer_delay_kappa_bound(0, 1) == pytest.approx(0.5, rel=1e-8)
    # the radius at the bound is 1 on the FMU-free map too
    (J1, p1), (J2, p2) = _arms()
    k = peer_delay_kappa_bound(1, 1)
    r = theorem2_delayed_radius(J1, J2, D_BAR, D_BAR, _kappa_M(J1, k), _kappa_M(J2, k), p1, p2, 1, 1)
    assert r == pytest.approx(1.0, abs=1e-6)
