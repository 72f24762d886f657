"""The hand's grasp centre in nominal grasps, and the Shadow hand's power pre-shape."""

from __future__ import annotations

import math

import numpy as np
import pytest

import nearcontact as nc
from nearcontact.errors import GraspError
from nearcontact.grasp.sampling import SHADOW_POWER, nominal_grasps, place_grasps, preshapes


def _on_line(p, origin, direction):
    """Distance of points ``p`` (m, 3) from the lines ``origin + t direction``."""
    v = p - origin
    return np.linalg.norm(v - np.sum(v * direction, axis=1)[:, None] * direction, axis=1)


@pytest.fixture(scope="module")
def sphere():
    return nc.prepare_object("sphere-m", hand_span=0.3)


def test_grasp_center_moves_the_approach_line_by_the_stated_amount(sphere):
    """Same draws with and without a grasp centre c: the rotations are equal and the
    point c (hand frame) sits on the line the palm centre sat on before."""
    hand = nc.load_hand("barrett")
    c = np.array([0.012, -0.008, 0.0])
    moved = hand.with_grasp_center(c)
    kw = {"approaches": ("top", "side"), "min_contact_links": 0}
    a = nominal_grasps(hand, sphere, 6, 5, **kw)
    b = nominal_grasps(moved, sphere, 6, 5, **kw)
    np.testing.assert_array_equal(a.T_object_hand[:, :3, :3], b.T_object_hand[:, :3, :3])
    R, z = b.T_object_hand[:, :3, :3], b.T_object_hand[:, :3, 2]
    aimed = b.T_object_hand[:, :3, 3] + R @ c
    assert _on_line(aimed, a.T_object_hand[:, :3, 3], z).max() < 1e-9
    # the palm centres moved sideways by c (the component across the approach line)
    shift = a.T_object_hand[:, :3, 3] - b.T_object_hand[:, :3, 3]
    across = shift - np.sum(shift * z, axis=1)[:, None] * z
    np.testing.assert_allclose(np.linalg.norm(across, axis=1), np.linalg.norm(c), atol=1e-9)


def test_place_grasps_casts_from_the_center(sphere):
    """A hand aimed through the sphere's centre with c puts c at the standoff."""
    hand = nc.load_hand("pr2")
    c = np.array([0.0, 0.0, 0.03])  # a point 3 cm in front of the palm
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach -z (from above)
    T[:3, 3] = [0.0, 0.0, 0.5 + c[2]]  # c at height 0.5
    q = hand.open_configuration()[None]
    r = float(sphere.max_radius)
    palm = place_grasps(hand, sphere, T[None], q, standoff=0.2, clearance=1e-3)
    aimed = place_grasps(hand, sphere, T[None], q, standoff=0.2, clearance=1e-3, center=c)
    assert palm.ok[0] and aimed.ok[0]
    # far standoff: no back-off, so the cast point sits exactly at the standoff
    np.testing.assert_allclose(palm.T_object_hand[0, 2, 3], r + 0.2, atol=2e-3)
    np.testing.assert_allclose(aimed.T_object_hand[0, 2, 3] - c[2], r + 0.2, atol=2e-3)
    with pytest.raises(GraspError, match="center"):
        place_grasps(hand, sphere, T[None], q, center=[0.0, 1.0])


def test_barrett_and_pr2_draws_unchanged():
    """Pinned on the base commit 1ee2cc6 (before the grasp centre existed)."""
    for name, expect in PINNED.items():
        hand = nc.load_hand(name)
        assert not hand.grasp_center.any()
        obj = nc.prepare_object("cube-m", hand_span=hand.span)
        g = nominal_grasps(hand, obj, 6, np.random.default_rng(3), approaches=("top", "side"))
        got = [float(g.T_object_hand[:, :3, 3].sum()), float(g.T_object_hand[0, 0, 3])]
        # 1e-9 m: far below any change of the draws (millimetres), above the float
        # differences between machines and library builds (1.6e-10 seen)
        np.testing.assert_allclose(got, expect, rtol=0, atol=1e-9)
        # an explicit zero centre is the same arithmetic, bit for bit
        z = nominal_grasps(hand.with_grasp_center([0, 0, 0]), obj, 6, 3)
        np.testing.assert_array_equal(
            z.T_object_hand, nominal_grasps(hand, obj, 6, 3).T_object_hand
        )


#: sum of the translations of the 6 poses, x of the first pose (base commit 1ee2cc6)
PINNED = {
    "barrett": [0.6161476630347817, -0.005780967722577767],
    "pr2": [0.25694654990744875, -0.004370677316508592],
}


def test_shadow_power_preshape():
    hand = nc.load_hand("shadow")
    p = preshapes(hand)
    assert list(p) == ["power"]
    for name, q in zip(hand.dof_names, p["power"], strict=True):
        np.testing.assert_allclose(q, math.radians(SHADOW_POWER.get(name, 0.0)))
    np.testing.assert_allclose(hand.grasp_center, [0.05, 0.0, 0.0])
    # the grasp centre is on the knuckle line, toward the fingertips (+x)
    fk = hand.forward_kinematics(hand.open_configuration())[0]
    knuckles = [fk[hand.link_index(f"{f}proximal"), 0, 3] for f in ("ff", "mf", "rf")]
    assert min(knuckles) - 0.005 < hand.grasp_center[0] < max(knuckles) + 0.005


@pytest.mark.parametrize("obj_name", ["sphere-m", "cube-m"])
def test_shadow_nominal_top_grasps_oppose_the_thumb(obj_name):
    """Closing from the nominal top grasp touches with the thumb and a finger."""
    hand = nc.load_hand("shadow")
    obj = nc.prepare_object(obj_name, hand_span=hand.span)
    g = nominal_grasps(hand, obj, 3, 0, approaches=("top",))
    res = nc.close_hand(hand, obj, g.T_object_hand, g.q0, record_trajectory=False)
    names = hand.link_names
    for c in res.contacts:
        touched = {names[int(i)] for i in np.unique(c.link)}
        assert any(n.startswith("th") for n in touched), touched
        assert any(n[:2] in ("ff", "mf", "rf", "lf") for n in touched), touched
