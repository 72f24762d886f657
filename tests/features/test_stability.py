"""The paper's first claim: features are stable under small noise, contacts are not.

For small perturbations of the pose (1 mm translation, 0.01 rad rotation) and the
joints (0.01 rad) of a Barrett grasp on a cube, every signed distance pixel changes by
at most a constant times the displacement of its grid point. The TSDF is 1-Lipschitz
and its trilinear interpolant is sqrt(3)-Lipschitz at worst, so the constant is <= 1.8;
measured here about 0.83. The wedge is stable in distribution (see the test). The number of contact points of the same configurations
after closing jumps (measured: 59 to 73 for 24 perturbations).
"""

from __future__ import annotations

import numpy as np
import pytest

import nearcontact as nc
from nearcontact.conventions import axis_angle_to_matrix, look_at_transform, make_transform

LIPSCHITZ_BOUND = 1.8


@pytest.fixture(scope="module")
def setup():
    hand = nc.load_hand("barrett")
    obj = nc.prepare_object("cube-m", hand_span=hand.span)
    T0 = look_at_transform([0.0, 0.0, 0.03 + 0.015], [0.0, 0.0, -1.0], up_hint=(1.0, 0.0, 0.0))
    q0 = np.array([0.0, 0.3, 0.3, 0.3])
    rng = np.random.default_rng(0)
    n = 24
    dt = rng.normal(size=(n, 3))
    dt *= 1e-3 / np.linalg.norm(dt, axis=1, keepdims=True)
    R = axis_angle_to_matrix(rng.normal(size=(n, 3)), np.full(n, 0.01))
    Tp = make_transform(R, dt) @ T0
    dq = rng.choice([-0.01, 0.01], size=(n, 4))
    dq[:, 0] = 0.0  # spread stays: it is not a closing DOF
    qp = np.clip(q0 + dq, hand.dof_limits[:, 0], hand.dof_limits[:, 1])
    return hand, obj, T0, q0, Tp, qp


def test_features_change_boundedly(setup):
    hand, obj, T0, q0, Tp, qp = setup
    f0 = nc.signed_distance_feature(hand, obj.sdf, T0, q0)
    f = nc.signed_distance_feature(hand, obj.sdf, Tp, qp)
    p0, _ = hand.grid_points(T0, q0)
    p, _ = hand.grid_points(Tp, qp)
    dp = np.linalg.norm(p - p0, axis=-1)  # (B, G, H, W) grid point displacement
    df = np.abs(f - f0)
    assert dp.max() < 5e-3  # the perturbation is small: a few millimetres at most
    ratio = df.max(axis=(1, 2, 3)) / dp.max(axis=(1, 2, 3))
    assert ratio.max() <= LIPSCHITZ_BOUND
    # the wedge is stable in distribution: rays grazing an edge may switch surfaces
    # (measured: per-ray change median 0.74 mm, 90th percentile 2.8 mm for grid points
    # moved <= 2.6 mm; 2 % of rays flip between hit and miss)
    w0 = nc.wedge_feature(hand, obj.caster, T0, q0)
    w = nc.wedge_feature(hand, obj.caster, Tp, qp)
    both = (w0 >= 0) & (w >= 0)
    change = np.abs(w - w0)[both]
    assert np.percentile(change, 50) <= 0.5 * dp.max()
    assert np.percentile(change, 90) <= 1.5 * dp.max()
    assert ((w0 >= 0) != (w >= 0)).mean() < 0.05


def test_contact_count_jumps(setup):
    hand, obj, T0, q0, Tp, qp = setup
    res = nc.close_hand(hand, obj, np.concatenate([T0[None], Tp]), np.concatenate([q0[None], qp]))
    counts = np.array([len(c.points) for c in res.contacts])
    assert counts.min() > 0
    assert counts.max() - counts.min() >= 3  # a discrete quantity jumps under the same noise
