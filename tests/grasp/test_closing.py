"""Auto-grasp: contact at the threshold, limits, breakaway, no penetration, batching."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import nearcontact as nc
from nearcontact.conventions import (
    CONTACT_THRESHOLD,
    invert_transform,
    make_transform,
    transform_points,
)
from nearcontact.errors import ConfigurationError, InputShapeError
from nearcontact.grasp.closing import close_hand, link_distances
from nearcontact.grasp.closing.merging import merge_contact_rows
from nearcontact.grasp.contacts import merge_patches

THR = CONTACT_THRESHOLD


@pytest.fixture(scope="module")
def pr2():
    return nc.load_hand("pr2")


@pytest.fixture(scope="module")
def barrett():
    return nc.load_hand("barrett")


def _obj(name):
    return nc.prepare_object(name, hand_span=0.3)


def _signed_to_mesh(mesh, points):
    """Brute-force signed distance (trimesh closest point + containment), + outside."""
    _, d, _ = trimesh.proximity.closest_point(mesh, points)
    inside = mesh.contains(points)
    return np.where(inside, -d, d)


def _link_points(mesh, n=3000, seed=7):
    s, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.concatenate([mesh.vertices, s])


def _pr2_pose_above(z):
    # hand +z = -object z (approach from above), hand y = object y (closing axis)
    R = np.array([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]])
    return make_transform(R, [0.0, 0.0, z])


def test_pr2_stops_at_box_faces_within_threshold(pr2):
    obj = _obj("box-m")  # extents 0.04 x 0.06 x 0.09: closing along y meets the 0.06 faces
    T = _pr2_pose_above(0.095)
    res = close_hand(pr2, obj, T)
    assert res.stopped[0, 0] == "contact"
    assert not res.initial_collision[0]
    T_hl = pr2.forward_kinematics_joints(res.joint_values)[0]
    for name in ("l_finger_pad", "r_finger_pad"):
        li = pr2.link_index(name)
        pts = transform_points(T @ T_hl[li], _link_points(pr2.links[li].mesh))
        d = _signed_to_mesh(obj.mesh, pts)
        assert 0.0 < d.min() <= THR, (name, d.min())
    # gap = box width + the two pad clearances, each in (0, THR]
    assert 0.06 < res.q[0, 0] <= 0.06 + 2 * THR + 1e-12
    assert len(res.contacts[0]) >= 2
    assert set(res.contacts[0].link.tolist()) == {
        pr2.link_index("l_finger_pad"),
        pr2.link_index("r_finger_pad"),
    }
    # normals push into the box along -+y at the two faces
    n = res.contacts[0].normals
    assert np.allclose(np.abs(n[:, 1]), 1.0, atol=1e-6)


def test_fingers_without_object_reach_their_limits(pr2, barrett):
    # without self-collision (with it the PR2 pads meet and the Barrett fingers reach
    # the palm first: tests/grasp/test_selfcollision.py)
    far = make_transform(None, [1.0, 1.0, 1.0])
    r = close_hand(pr2, _obj("cube-s"), far, self_collision=False)
    assert r.stopped[0, 0] == "limit" and r.q[0, 0] == pr2.dof_limits[0, 0]
    r = close_hand(barrett, _obj("cube-s"), far, self_collision=False)
    assert list(r.stopped[0]) == ["static", "limit", "limit", "limit"]
    np.testing.assert_array_equal(r.q[0, 1:], barrett.dof_limits[1:, 1])
    assert all(len(c) == 0 for c in r.contacts)
    assert np.isinf(r.t_first_contact[0])


def _barrett_cage_pose():
    # sphere-s (r = 25 mm) centred 60 mm in front of the palm, between the open fingers
    return invert_transform(make_transform(None, [0.0, 0.0, 0.06]))


def test_barrett_breakaway(barrett):
    obj = _obj("sphere-s")
    res = close_hand(barrett, obj, _barrett_cage_pose())
    assert list(res.stopped[0]) == ["static", "contact", "contact", "contact"]
    coupled = barrett.joint_positions(res.q)[0]
    broke = 0
    for f in (1, 2, 3):
        jp = barrett.joint_index(f"f{f}_proximal_joint")
        jd = barrett.joint_index(f"f{f}_distal_joint")
        # the distal joint always follows the coupling of the final DOF value
        assert res.joint_values[0, jd] == pytest.approx(coupled[jd], abs=1e-12)
        if np.isfinite(res.frozen_q[0, jp]):
            broke += 1
            assert res.joint_values[0, jp] < coupled[jp] - 1e-3
    assert broke >= 1
    # each finger's distal link ends in contact
    for f in (1, 2, 3):
        assert res.link_distance[0, barrett.link_index(f"f{f}_distal")] <= THR


def _check_no_penetration(hands, names, n_pts):
    rng = np.random.default_rng(3)
    for name in names:
        obj = _obj(name)
        for hand in hands:
            g = nc.nominal_grasps(hand, obj, 2, rng)
            res = close_hand(hand, obj, g.T_object_hand, g.q0, record_trajectory=False)
            T_hl = hand.forward_kinematics_joints(res.joint_values)
            verts = np.asarray(obj.mesh.vertices)
            for b in range(len(g)):
                for li, lk in enumerate(hand.links):
                    if lk.mesh is None:
                        continue
                    T = res.T_object_hand[b] @ T_hl[b, li]  # the final pose (compliant PR2)
                    # link surface (independent dense sample) against the object
                    pts = transform_points(T, _link_points(lk.mesh, n_pts, seed=11 + li))
                    d = _signed_to_mesh(obj.mesh, pts)
                    assert d.min() >= -THR, (name, hand.name, lk.name, d.min())
                    # object vertices against the link mesh
                    v_l = transform_points(invert_transform(T), verts)
                    near = np.all(
                        (v_l > lk.mesh.bounds[0] - 0.01) & (v_l < lk.mesh.bounds[1] + 0.01), axis=1
                    )
                    if near.any() and lk.mesh.is_watertight:
                        dl = _signed_to_mesh(lk.mesh, v_l[near])
                        assert dl.min() >= -THR, (name, hand.name, lk.name, dl.min())


def test_no_penetration_on_shapes(barrett, pr2):
    _check_no_penetration([barrett], ("cube-s", "cone-s", "sphere-s"), 400)
    _check_no_penetration([pr2], ("cylinder-s",), 400)


@pytest.mark.slow
def test_no_penetration_on_shape_library(barrett, pr2):
    names = ("cube-s", "box-s", "cylinder-s", "cone-s", "sphere-s", "ellipsoid-s")
    _check_no_penetration([barrett, pr2], names, 1500)


def test_batched_equals_per_grasp_loop(barrett):
    obj = _obj("sphere-s")
    rng = np.random.default_rng(5)
    g = nc.nominal_grasps(barrett, obj, 5, rng)
    T = np.concatenate([g.T_object_hand, _barrett_cage_pose()[None]])
    q0 = np.concatenate([g.q0, barrett.open_configuration()[None]])
    batched = close_hand(barrett, obj, T, q0)
    for b in range(len(T)):
        one = close_hand(barrett, obj, T[b], q0[b])
        np.testing.assert_allclose(one.q[0], batched.q[b], atol=1e-12)
        np.testing.assert_allclose(one.joint_values[0], batched.joint_values[b], atol=1e-12)
        np.testing.assert_array_equal(one.stop_reason[0], batched.stop_reason[b])
        assert len(one.contacts[0]) == len(batched.contacts[b])
        np.testing.assert_allclose(one.near_contact_q[0], batched.near_contact_q[b], atol=1e-12)


def test_trajectory_and_near_contact(barrett):
    obj = _obj("sphere-s")
    T = _barrett_cage_pose()
    res = close_hand(barrett, obj, T, trajectory_dt=0.01)
    q0 = barrett.open_configuration()
    np.testing.assert_allclose(res.trajectory[0, 0], barrett.joint_positions(q0)[0], atol=1e-12)
    np.testing.assert_allclose(res.trajectory[0, -1], res.joint_values[0], atol=1e-12)
    np.testing.assert_allclose(res.trajectory_q[0, -1], res.q[0], atol=1e-12)
    k = res.near_contact_index[0]
    assert res.trajectory_t[k] < res.t_first_contact[0] <= res.trajectory_t[k] + 0.01 + 1e-9
    # before the first contact nothing touches (within one advancement step of the
    # detection a link may already be inside the threshold, but never at the surface)
    d = link_distances(barrett, obj, T, res.near_contact_q)
    assert d.min() > 0.0
    # with a gap: the first sample with the closest link within 5 mm
    g = close_hand(barrett, obj, T, trajectory_dt=0.01, near_contact_gap=0.005)
    kg = g.near_contact_index[0]
    dg = link_distances(barrett, obj, T, None, joint_values=g.trajectory[:, kg])
    assert dg.min() <= 0.005
    if kg > 0:
        dp = link_distances(barrett, obj, T, None, joint_values=g.trajectory[:, kg - 1])
        assert dp.min() > 0.005


def test_batched_merge_matches_merge_patches(barrett):
    obj = _obj("sphere-s")
    res = close_hand(barrett, obj, _barrett_cage_pose(), merge_contacts=False)
    raw = res.raw_contacts[0]
    rows = np.column_stack([raw.points, raw.normals, raw.distance])
    starts = np.array([0, len(raw)])
    prow, plink, _, _ = merge_contact_rows(rows, raw.link, starts, 0.005)
    ref = merge_patches(raw, 0.005)
    np.testing.assert_array_equal(plink, ref.link)
    np.testing.assert_allclose(prow[:, :3], ref.points, atol=1e-12)
    np.testing.assert_allclose(prow[:, 3:6], ref.normals, atol=1e-12)
    np.testing.assert_allclose(prow[:, 6], ref.distance, atol=1e-15)


def test_bad_input(barrett):
    obj = _obj("cube-s")
    with pytest.raises(ConfigurationError, match="q0"):
        close_hand(barrett, obj, np.eye(4), np.zeros(3))
    with pytest.raises(ConfigurationError, match="spread"):
        close_hand(barrett, obj, np.eye(4), [-1.0, 0, 0, 0])
    with pytest.raises(InputShapeError, match="T_object_hand"):
        close_hand(barrett, obj, np.zeros((4, 4)))


def test_flat_pad_patch_keeps_its_extremes(pr2):
    """A pad flat on a box face is one patch represented by several extreme points, so
    two opposed pads resist torque about the line between them (force closure)."""
    from nearcontact.grasp.quality import epsilon

    obj = _obj("box-m")
    T = invert_transform(make_transform(None, [0.0, 0.0, 0.07]))
    res = close_hand(pr2, obj, T)
    one = close_hand(pr2, obj, T, patch_points=1)
    c, c1 = res.contacts[0], one.contacts[0]
    assert len(c1) == 2 and len(c) > len(c1)
    per_link = {int(k): int((c.link == k).sum()) for k in np.unique(c.link)}
    assert len(per_link) == 2 and min(per_link.values()) >= 3
    e = epsilon(c.points, c.normals, center=obj.center_of_mass, torque_scale=1 / obj.max_radius)
    e1 = epsilon(c1.points, c1.normals, center=obj.center_of_mass, torque_scale=1 / obj.max_radius)
    assert e.force_closure and e.value > 0
    assert not e1.force_closure


def test_closing_cache_releases_dropped_objects(barrett):
    """The per-object closing grids live as long as the prepared object, no longer."""
    import gc

    from nearcontact.grasp.closing import bounds

    obj = nc.prepare_object("cube-s")
    T = invert_transform(make_transform(None, [0.0, 0.0, 0.12]))
    close_hand(barrett, obj, T, record_trajectory=False)
    key = id(obj)
    assert key in bounds._OBJECT_CACHE
    del obj
    gc.collect()
    assert key not in bounds._OBJECT_CACHE


def test_bad_q0_types_are_typed_errors(barrett):
    """validate_q at the entry: non-numeric, NaN/inf and wrong row counts are typed."""
    obj = _obj("cube-s")
    T = np.stack([np.eye(4)] * 3)
    for bad in ("abc", [0.0, np.nan, 0.0, 0.0], [[0.0] * 4] * 2):
        with pytest.raises(ConfigurationError, match="q0"):
            close_hand(barrett, obj, T, bad)
        with pytest.raises(InputShapeError, match="q0"):
            close_hand(barrett, obj, T, bad)
    with pytest.raises(InputShapeError, match="q"):
        link_distances(barrett, obj, T, "abc")
