"""Hand self-collision while closing: links of different fingers, and fingers against the
palm, stop on each other (real meshes; distances checked with trimesh)."""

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
from nearcontact.grasp.closing import close_hand
from nearcontact.grasp.closing.selfcollision import self_pairs
from nearcontact.grasp.sampling import preshapes

THR = CONTACT_THRESHOLD
FAR = make_transform(None, [1.0, 1.0, 1.0])  # the object far away: the hand closes on air
TOL = 2e-4  # between the link samples a surface may come closer (sagitta), metres


@pytest.fixture(scope="module")
def shadow():
    return nc.load_hand("shadow")


@pytest.fixture(scope="module")
def obj():
    return nc.prepare_object("sphere-s")


def _pair_signed(hand, jv, a, b, n=1500):
    """Brute-force smallest signed distance between links ``a`` and ``b`` at joint values
    ``jv``: dense surface samples of each against the other's mesh (trimesh closest
    point and containment), negative inside."""
    T = hand.forward_kinematics_joints(jv[None])[0]
    out = []
    for x, y in ((a, b), (b, a)):
        lx, ly = hand.link_index(x), hand.link_index(y)
        mesh = hand.links[lx].mesh
        s, _ = trimesh.sample.sample_surface(mesh, n, seed=7)
        p = transform_points(invert_transform(T[ly]) @ T[lx], np.concatenate([mesh.vertices, s]))
        other = hand.links[ly].mesh
        _, d, _ = trimesh.proximity.closest_point(other, p)
        out.append(float(np.where(other.contains(p), -d, d).min()))
    return min(out)


def _pair_index(hand, res, a, b):
    la, lb = sorted((hand.link_index(a), hand.link_index(b)))
    rows = np.flatnonzero((res.self_pairs[:, 0] == la) & (res.self_pairs[:, 1] == lb))
    assert rows.size == 1, (a, b)
    return int(rows[0])


def test_pair_rule_shadow(shadow):
    names = shadow.link_names
    pairs = {(names[a], names[b]) for a, b in self_pairs(shadow)}
    assert ("ffdistal", "thdistal") in pairs and ("ffmiddle", "mfmiddle") in pairs
    assert ("palm", "ffdistal") in pairs  # finger against the palm (base)
    assert ("palm", "ffknuckle") not in pairs  # adjacent
    assert ("ffproximal", "ffmiddle") not in pairs  # adjacent, one finger
    assert ("ffknuckle", "ffdistal") not in pairs  # one serial chain of one finger
    assert ("thproximal", "thmiddle") not in pairs  # one chain (their meshes overlap)
    assert ("forearm", "palm") not in pairs  # neither ever moves


def test_shadow_thumb_stops_on_the_index_finger(shadow, obj):
    """A power pre-shape closing on air: without self-collision the thumb passes through
    the index finger; with it the thumb and index stop within the threshold."""
    q0 = preshapes(shadow)["power"]
    off = close_hand(shadow, obj, FAR, q0, self_collision=False)
    assert set(off.stopped[0]) == {"limit", "static"}
    assert off.self_pairs.shape == (0, 2)
    jv_off = off.joint_values[0]
    assert _pair_signed(shadow, jv_off, "thdistal", "ffdistal") < -1e-3  # 1.4 mm deep
    assert _pair_signed(shadow, jv_off, "thdistal", "ffmiddle") < -1e-3

    on = close_hand(shadow, obj, FAR, q0)  # default: on
    stopped = dict(zip(shadow.dof_names, on.stopped[0], strict=True))
    assert stopped["THJ1"] == "self_contact" and stopped["FFJ3"] == "self_contact"
    k = _pair_index(shadow, on, "ffdistal", "thdistal")
    assert on.self_contact[0, k] and 0.0 < on.self_distance[0, k] <= THR
    jv_on = on.joint_values[0]
    for a, b in (("thdistal", "ffdistal"), ("thdistal", "ffmiddle"), ("thdistal", "mfdistal")):
        assert _pair_signed(shadow, jv_on, a, b) >= -TOL, (a, b)
    # no pair that was checked ends inside another link
    checked = ~on.self_ignored[0]
    assert on.self_distance[0, checked].min() > 0.0
    # self contacts are not object contacts
    assert len(on.contacts[0]) == 0 and np.isinf(on.t_first_contact[0])
    # the ring and little fingers meet nothing: adjacent links are excluded and the
    # palm / proximal overlap at the pre-shape is ignored, so they close fully
    for d in ("RFJ3", "RFJ0", "LFJ3", "LFJ0"):
        assert stopped[d] == "limit", d
    ignored = {
        (shadow.link_names[a], shadow.link_names[b])
        for (a, b), i in zip(on.self_pairs, on.self_ignored[0], strict=True)
        if i
    }
    assert ("palm", "ffproximal") in ignored and ("palm", "lfproximal") in ignored
    assert _pair_signed(shadow, shadow.joint_positions(q0[None])[0], "palm", "ffproximal") < 0


def test_pr2_pads_meet(obj):
    pr2 = nc.load_hand("pr2")
    r = close_hand(pr2, obj, FAR)
    assert r.stopped[0, 0] == "self_contact"
    assert 0.0 < r.q[0, 0] <= 2 * THR + 1e-12  # the pads stop short of each other
    k = _pair_index(pr2, r, "l_finger_pad", "r_finger_pad")
    assert r.self_contact[0, k]
    assert 0.0 < _pair_signed(pr2, r.joint_values[0], "l_finger_pad", "r_finger_pad") <= THR


def test_off_is_the_closing_without_pairs(obj):
    """``self_collision=False`` takes none of the new paths: no pairs, no self stops, and
    the Barrett cage closing is the same as with self-collision where nothing meets."""
    barrett = nc.load_hand("barrett")
    T = invert_transform(make_transform(None, [0.0, 0.0, 0.06]))
    off = close_hand(barrett, obj, T, self_collision=False)
    on = close_hand(barrett, obj, T)
    expect = ["static", "contact", "contact", "contact"]
    assert list(off.stopped[0]) == list(on.stopped[0]) == expect
    assert not on.self_contact.any() and off.self_contact.shape == (1, 0)
    # the same links stop on the object, each within the threshold (the DOF groups of
    # the fingers share one clock with self-collision, so the steps and the exact stop
    # inside the threshold differ)
    for r in (on, off):
        touching = r.link_distance[0] <= THR
        assert touching.sum() >= 3 and (r.link_distance[0][touching] > 0).all()
    np.testing.assert_array_equal(on.link_distance[0] <= THR, off.link_distance[0] <= THR)
