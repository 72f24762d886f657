"""The search space: pre-shape spaces per hand, rotations, start poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

import nearcontact as nc
from nearcontact.conventions import axis_angle_to_matrix, look_at_transform
from nearcontact.errors import ConfigurationError
from nearcontact.plan.space import (
    Candidates,
    SearchSpace,
    approach_roll,
    perturb_rotations,
    preshape_space,
    random_rotations,
    rotation_angle,
)


def test_barrett_space_is_the_spread_over_the_preshape_range(barrett):
    ps = preshape_space(barrett)
    assert ps.names == ("spread",) and ps.kind == "barrett"
    assert ps.low[0] == 0.0 and ps.high[0] == pytest.approx(math.pi / 3)
    q = ps.q0([[0.0], [0.5], [5.0]])
    k = barrett.dof_names.index("spread")
    np.testing.assert_allclose(q[:, k], [0.0, 0.5, math.pi / 3])  # clipped to the bounds
    flex = [i for i in range(barrett.n_dof) if i != k]
    np.testing.assert_array_equal(
        q[:, flex], np.broadcast_to(barrett.open_configuration()[flex], (3, 3))
    )
    wide = preshape_space(barrett, {"spread": (0.0, math.pi)})
    assert wide.q0([[3.0]])[0, k] == pytest.approx(3.0)


def test_pr2_space_is_the_opening():
    hand = nc.load_hand("pr2")
    ps = preshape_space(hand)
    assert ps.names == ("opening",)
    np.testing.assert_allclose(ps.q0([[1.0]])[0], hand.open_configuration())
    np.testing.assert_allclose(ps.q0([[0.25]])[0], 0.25 * hand.dof_limits[0, 1])


def test_shadow_synergies_start_open_and_stay_in_limits():
    hand = nc.load_hand("shadow")
    ps = preshape_space(hand)
    assert ps.names == ("flex", "opposition", "spread") and ps.dim == 3
    np.testing.assert_array_equal(ps.q0(np.zeros((1, 3)))[0], hand.open_configuration())
    z = ps.sample(200, np.random.default_rng(0))
    q = ps.q0(z)
    assert np.all(q >= hand.dof_limits[:, 0] - 1e-12) and np.all(q <= hand.dof_limits[:, 1] + 1e-12)
    idx = {n: i for i, n in enumerate(hand.dof_names)}
    top = ps.q0([[0.3, 1.0, 1.0]])[0]
    assert top[idx["THJ5"]] == pytest.approx(hand.dof_limits[idx["THJ5"], 1])
    assert top[idx["FFJ4"]] == pytest.approx(math.radians(-20)) and top[idx["MFJ4"]] == 0.0
    assert top[idx["FFJ3"]] > 0 and top[idx["WRJ1"]] == 0.0  # flexed, wrist untouched

    # the opposition synergy brings the thumb toward the middle finger (measured claim)
    def tip_gap(q):
        T = hand.forward_kinematics(q)[0]
        p = []
        for name in ("thdistal", "mfdistal"):
            i = hand.link_index(name)
            c = np.asarray(hand.links[i].mesh.vertices).mean(axis=0)
            p.append(T[i, :3, :3] @ c + T[i, :3, 3])
        return np.linalg.norm(p[0] - p[1])

    vel = hand.dof_velocities > 0
    half = lambda q: np.where(vel, q + 0.5 * (hand.dof_limits[:, 1] - q), q)  # noqa: E731
    assert tip_gap(half(ps.q0([[0, 1.0, 0]])[0])) < tip_gap(half(ps.q0([[0, 0.0, 0]])[0])) - 0.01


def test_generic_space_for_a_model_file(shared):
    urdf = shared("hands", "barrett_bh8", "bhand_model.urdf")
    hand = nc.load_hand(urdf)
    ps = preshape_space(hand)
    assert ps.kind == "generic" and ps.names[0] == "preclose"
    np.testing.assert_allclose(ps.q0(np.zeros((1, ps.dim)))[0][hand.dof_velocities != 0],
                               hand.open_configuration()[hand.dof_velocities != 0])  # fmt: skip


def test_bad_bounds_are_refused(barrett):
    with pytest.raises(ConfigurationError, match="not one of"):
        preshape_space(barrett, {"aperture": (0, 1)})
    with pytest.raises(ConfigurationError, match="lo <= hi"):
        preshape_space(barrett, {"spread": (1.0, 0.0)})


def test_random_rotations_are_rotations_and_respect_the_cap():
    rng = np.random.default_rng(0)
    R = random_rotations(4000, rng)
    np.testing.assert_allclose(
        R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    d = R[:, :, 2]
    assert np.all(np.abs(d.mean(axis=0)) < 0.05)  # uniform on the sphere: zero mean
    assert abs(np.mean(d[:, 2] > 0.5) - 0.25) < 0.03  # cap area fraction (1 - 0.5) / 2
    capped = random_rotations(500, rng, max_approach_z=0.25)
    assert capped[:, 2, 2].max() <= 0.25 + 1e-12


def test_perturbation_size_and_approach_roll_round_trip():
    rng = np.random.default_rng(1)
    R = random_rotations(300, rng)
    P = perturb_rotations(R, 0.05, rng)
    ang = rotation_angle(R, P)
    # |w| of an isotropic 3-D Gaussian: mean sigma * sqrt(8 / pi)
    assert ang.mean() == pytest.approx(0.05 * math.sqrt(8 / math.pi), rel=0.15)
    d = np.array([0.3, -0.4, 0.866])
    d /= np.linalg.norm(d)
    Rk = look_at_transform(np.zeros(3), d)[:3, :3] @ axis_angle_to_matrix([0, 0, 1.0], 1.1)
    dd, roll = approach_roll(Rk[None])
    np.testing.assert_allclose(dd[0], d, atol=1e-12)
    assert roll[0] == pytest.approx(1.1)


def test_start_poses_aim_at_the_offset_point(barrett, cylinder):
    space = SearchSpace.for_grasp(barrett, cylinder)
    c = space.sample(20, np.random.default_rng(2))
    T = space.start_poses(cylinder, c, reach=0.2)
    aim = np.einsum("bij,bj->bi", c.R[:, :, :2], c.offset)
    # aim point = origin + t * approach with t = max_radius + reach + 2 cm
    t = cylinder.max_radius + 0.2 + 0.02
    np.testing.assert_allclose(T[:, :3, 3] + t * c.R[:, :, 2], aim, atol=1e-12)
    assert np.all(np.abs(c.offset) <= space.max_offset) and np.all(c.standoff <= 0.02)
    moved = space.perturb(c, 0.25, np.random.default_rng(3))
    assert isinstance(moved, Candidates) and len(moved) == 20
    assert np.all(np.abs(moved.offset) <= space.max_offset)
    assert np.all((moved.z >= space.preshape.low) & (moved.z <= space.preshape.high))


def test_min_standoff_bounds_the_sampled_and_perturbed_standoff(barrett, cylinder):
    space = SearchSpace.for_grasp(barrett, cylinder, min_standoff=0.008)
    assert space.min_standoff == 0.008 and space.max_standoff == 0.02
    assert space.describe()["min_standoff"] == 0.008
    c = space.sample(400, np.random.default_rng(4))
    assert c.standoff.min() >= 0.008 and c.standoff.max() <= 0.02
    assert c.standoff.min() < 0.009 and c.standoff.max() > 0.019  # the whole interval
    moved = space.perturb(c, 0.5, np.random.default_rng(5))
    assert moved.standoff.min() == 0.008 and moved.standoff.max() <= 0.02  # clipped at it
    # a lower bound above the upper one: the interval is that one standoff
    fixed = SearchSpace.for_grasp(barrett, cylinder, min_standoff=0.03)
    assert fixed.max_standoff == 0.03
    np.testing.assert_array_equal(fixed.sample(10, np.random.default_rng(6)).standoff, 0.03)


def test_min_standoff_zero_draws_what_the_space_without_it_draws(barrett, cylinder):
    a = SearchSpace.for_grasp(barrett, cylinder)
    b = SearchSpace.for_grasp(barrett, cylinder, min_standoff=0.0)
    ca, cb = a.sample(50, np.random.default_rng(7)), b.sample(50, np.random.default_rng(7))
    np.testing.assert_array_equal(ca.standoff, cb.standoff)
    # perturbation of the standoff: sigma = scale * max_standoff, as before the bound
    ma = a.perturb(ca, 0.25, np.random.default_rng(8))
    noise = np.random.default_rng(8)
    noise.normal(size=(50, a.preshape.dim))  # the draws perturb makes first: pre-shape,
    perturb_rotations(ca.R, 0.15, noise)  # rotation, offset
    noise.normal(0.0, 0.25 * a.max_offset + 1e-12, (50, 2))
    want = np.clip(ca.standoff + noise.normal(0.0, 0.25 * 0.02 + 1e-12, 50), 0.0, 0.02)
    np.testing.assert_array_equal(ma.standoff, want)


@pytest.mark.parametrize("bad", [-0.001, math.nan, math.inf, "5mm", True])
def test_bad_min_standoff_is_refused(barrett, cylinder, bad):
    with pytest.raises(ConfigurationError, match="min_standoff"):
        SearchSpace.for_grasp(barrett, cylinder, min_standoff=bad)
