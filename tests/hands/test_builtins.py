"""Built-in hands: FK against poses computed by hand from the published dimensions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nearcontact.errors import HandModelError
from nearcontact.hands.loading import hand_names, load_hand

D = math.radians


def Rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def point(T, p):
    return T[:3, :3] @ np.asarray(p, float) + T[:3, 3]


def test_names_and_counts():
    assert hand_names() == ["barrett", "pr2", "shadow"]
    counts = {"barrett": (4, 7), "pr2": (1, 2), "shadow": (20, 15)}
    for name, (n_dof, n_grids) in counts.items():
        hand = load_hand(name)
        assert hand.n_dof == n_dof and len(hand.grids) == n_grids
        assert hand.dof_limits.shape == (n_dof, 2)
        assert hand.source == "builtin"
        lo, hi = hand.dof_limits.T
        q0 = hand.open_configuration()
        assert np.all((lo <= q0) & (q0 <= hi))
    shadow = load_hand("shadow")
    assert shadow.n_joints == 24 and shadow.n_links == 25
    driven = {}
    for joint, dof, mult, off in shadow.coupling():
        driven.setdefault(dof, []).append((joint, mult, off))
    for f in ("FF", "MF", "RF", "LF"):
        assert driven[f"{f}J0"] == [(f"{f}J2", 0.5, 0.0), (f"{f}J1", 0.5, 0.0)]
    assert sum(len(v) for v in driven.values()) == 24
    with pytest.raises(HandModelError, match="barrett, pr2, shadow"):
        load_hand("robotiq")


# ---------------------------------------------------------------------- Barrett
def barrett_tip(finger, spread, d):
    """Fingertip (hand frame) from 50 / 70 / 55 mm and the GraspIt! coupling, by hand."""
    t1 = d + D(5)
    t2 = d / 3 + D(40) - D(40)  # joint value minus the distal link's 40 deg rest offset
    if finger == 3:
        pivot, r = np.zeros(3), np.array([-1.0, 0.0, 0.0])
    elif finger == 1:
        pivot, r = np.array([0, 0.025, 0]), np.array([math.cos(spread), math.sin(spread), 0])
    else:
        pivot, r = np.array([0, -0.025, 0]), np.array([math.cos(spread), -math.sin(spread), 0])
    z = np.array([0.0, 0.0, 1.0])
    P = pivot + 0.050 * r + 0.010 * z
    tip = P + 0.070 * (math.cos(t1) * z - math.sin(t1) * r)
    tip = tip + 0.055 * (math.cos(t1 + t2) * z - math.sin(t1 + t2) * r)
    distal_dir = math.cos(t1 + t2) * z - math.sin(t1 + t2) * r
    return tip, distal_dir


@pytest.mark.parametrize(
    "q",
    [[0, 0, 0, 0], [D(90), D(30), D(60), D(144)], [D(180), D(144), 0, D(10)], [0.3, 1.1, 0.2, 2.0]],
)
def test_barrett_fingertips_by_hand(q):
    hand = load_hand("barrett")
    T = hand.forward_kinematics(q)[0]
    for f in (1, 2, 3):
        Td = T[hand.link_index(f"f{f}_distal")]
        tip, direction = barrett_tip(f, q[0], q[f])
        np.testing.assert_allclose(point(Td, [0, 0, 0.055]), tip, atol=1e-12)
        np.testing.assert_allclose(Td[:3, 2], direction, atol=1e-12)


def test_barrett_coupling_and_flags():
    hand = load_hand("barrett")
    for d in (0.0, 0.7, D(144)):
        jv = hand.joint_values([0.4, d, d, d])
        for f in (1, 2, 3):
            assert jv[f"f{f}_proximal_joint"] == pytest.approx(d + D(5))
            assert jv[f"f{f}_distal_joint"] == pytest.approx(d / 3 + D(40))
        assert jv["f1_spread"] == jv["f2_spread"] == pytest.approx(0.4)
    np.testing.assert_array_equal(hand.breakaway, [False, True, True, True])
    np.testing.assert_allclose(hand.dof_velocities, [0, 1, 1, 1])
    np.testing.assert_allclose(hand.dof_limits, [[0, math.pi]] + [[0, D(144)]] * 3)
    np.testing.assert_allclose(hand.open_configuration(), 0)


def test_barrett_closing_moves_fingers_inward_and_hand_frame():
    hand = load_hand("barrett")
    tips = []
    for d in (0.0, 0.3):
        T = hand.forward_kinematics([0, d, d, d])[0]
        tips.append([point(T[hand.link_index(f"f{f}_distal")], [0, 0, 0.055]) for f in (1, 2, 3)])
    tips = np.array(tips)
    assert np.all(tips[1, :2, 0] < tips[0, :2, 0])  # fingers 1, 2 (at +x) move toward -x
    assert tips[1, 2, 0] > tips[0, 2, 0]  # finger 3 (at -x) moves toward +x
    palm = hand.grids[0]
    np.testing.assert_allclose(palm.points[..., 2], 0.0, atol=1e-12)  # palm surface at z = 0
    np.testing.assert_allclose(palm.normals[..., 2], 1.0)  # facing +z (approach)
    assert np.all(tips[0, :, 2] > 0.1)  # fingers rise along +z


def test_barrett_span():
    hand = load_hand("barrett")
    # open: the distal links lean 45 deg inward; the farthest fingertip points are the
    # outer corners of finger 3's and fingers 1/2's distal links, about 0.11 m apart
    tip3, _ = barrett_tip(3, 0.0, 0.0)
    tip1, _ = barrett_tip(1, 0.0, 0.0)
    assert np.linalg.norm(tip1 - tip3) < hand.span < np.linalg.norm(tip1 - tip3) + 0.1
    assert 0.08 < hand.span < 0.2


# ---------------------------------------------------------------------- PR2
@pytest.mark.parametrize("gap", [0.0, 0.03, 0.09])
def test_pr2_pads_by_hand(gap):
    hand = load_hand("pr2")
    T = hand.forward_kinematics([gap])[0]
    Tl = T[hand.link_index("l_finger_pad")]
    Tr = T[hand.link_index("r_finger_pad")]
    np.testing.assert_allclose(Tl[:3, 3], [0, gap / 2, 0.075], atol=1e-15)
    np.testing.assert_allclose(Tr[:3, 3], [0, -gap / 2, 0.075], atol=1e-15)
    np.testing.assert_allclose(Tr[:3, :3], Rz(math.pi), atol=1e-15)
    P, N = hand.grid_points(np.eye(4), [gap])
    np.testing.assert_allclose(P[0, 0, ..., 1], gap / 2, atol=1e-12)
    np.testing.assert_allclose(P[0, 1, ..., 1], -gap / 2, atol=1e-12)
    np.testing.assert_allclose(N[0, 0, ..., 1], -1.0, atol=1e-12)  # pads face each other
    np.testing.assert_allclose(N[0, 1, ..., 1], 1.0, atol=1e-12)


def test_pr2_closing_direction_and_span():
    hand = load_hand("pr2")
    assert hand.dof_velocities[0] == -1.0
    np.testing.assert_allclose(hand.open_configuration(), [0.09])
    # pad outer faces at +-(0.045 + 0.006), pads 0.022 x 0.03: the far corners
    assert hand.span == pytest.approx(math.sqrt(0.102**2 + 0.022**2 + 0.03**2), rel=1e-9)


# ---------------------------------------------------------------------- Shadow
def T_hand_palm(w2=0.0, w1=0.0):
    """Palm pose in the hand frame, by hand: hand x = palm z, y = -palm x, z = -palm y, origin
    at the palmar face centre (0, -0.01, 0.0475) of the palm at zero wrist angles."""
    R_hp = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], float)
    T_h_p0 = np.eye(4)
    T_h_p0[:3, :3] = R_hp
    T_h_p0[:3, 3] = -R_hp @ np.array([0, -0.01, 0.0475])
    # wrist: WRJ2 about y at the forearm origin, WRJ1 about x 0.034 higher
    T_root_palm = np.eye(4)
    T_root_palm[:3, :3] = Ry(w2) @ Rx(w1)
    T_root_palm[:3, 3] = Ry(w2) @ np.array([0, 0, 0.034])
    T_root_palm0 = np.eye(4)
    T_root_palm0[:3, 3] = (0, 0, 0.034)
    return T_h_p0 @ np.linalg.inv(T_root_palm0) @ T_root_palm


def shadow_finger_tip(knuckle, abd_sign, j4, j3, j0):
    R4 = Ry(abd_sign * j4)
    b = j0 / 2
    tip = np.array(knuckle, float) + R4 @ (
        Rx(j3) @ [0, 0, 0.045] + Rx(j3 + b) @ [0, 0, 0.025] + Rx(j3 + 2 * b) @ [0, 0, 0.026]
    )
    return tip


def shadow_thumb_tip(t5, t4, t3, t2, t1):
    R = Ry(D(45)) @ Rz(-t5) @ Rx(t4)
    p = np.array([0.034, -0.00858, 0.029]) + R @ [0, 0, 0.038]
    R = R @ Rx(t3) @ Ry(-t2)
    p = p + R @ [0, 0, 0.032]
    R = R @ Ry(-t1)
    return p + R @ [0, 0, 0.0275]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_shadow_tips_by_hand(seed):
    hand = load_hand("shadow")
    lo, hi = hand.dof_limits.T
    q = np.random.default_rng(seed).uniform(lo, hi)
    if seed == 0:
        q[:] = 0.0
    v = dict(zip(hand.dof_names, q, strict=True))
    T = hand.forward_kinematics(q)[0]
    Thp = T_hand_palm(v["WRJ2"], v["WRJ1"])
    np.testing.assert_allclose(T[hand.link_index("palm")], Thp, atol=1e-12)
    fingers = {
        "ff": ((0.033, 0, 0.095), -1),
        "mf": ((0.011, 0, 0.099), -1),
        "rf": ((-0.011, 0, 0.095), 1),
    }
    for f, (k, sign) in fingers.items():
        F = f.upper()
        tip = shadow_finger_tip(k, sign, v[f"{F}J4"], v[f"{F}J3"], v[f"{F}J0"])
        got = point(T[hand.link_index(f"{f}distal")], [0, 0, 0.026])
        np.testing.assert_allclose(got, point(Thp, tip), atol=1e-12)
    # little finger: metacarpal joint about (0.573576, 0, 0.819152) at (-0.033, 0, 0.02071)
    from nearcontact.conventions import axis_angle_to_matrix

    R5 = axis_angle_to_matrix(np.array([0.573576, 0, 0.819152]), v["LFJ5"])
    k = np.array([-0.033, 0, 0.02071]) + R5 @ [0, 0, 0.06579]
    local = shadow_finger_tip((0, 0, 0), 1, v["LFJ4"], v["LFJ3"], v["LFJ0"])
    got = point(T[hand.link_index("lfdistal")], [0, 0, 0.026])
    np.testing.assert_allclose(got, point(Thp, k + R5 @ local), atol=1e-12)
    tip = shadow_thumb_tip(v["THJ5"], v["THJ4"], v["THJ3"], v["THJ2"], v["THJ1"])
    got = point(T[hand.link_index("thdistal")], [0, 0, 0.0275])
    np.testing.assert_allclose(got, point(Thp, tip), atol=1e-12)


def test_shadow_hand_frame_and_closing():
    hand = load_hand("shadow")
    q0 = hand.open_configuration()
    np.testing.assert_allclose(q0, 0)
    T = hand.forward_kinematics(q0)[0]
    palm = hand.links[hand.link_index("palm")]
    V = (
        np.asarray(palm.mesh.vertices) @ T[hand.link_index("palm"), :3, :3].T
        + T[hand.link_index("palm"), :3, 3]
    )
    assert V[:, 2].max() == pytest.approx(0.0, abs=1e-12)  # palmar face at z = 0
    face = V[np.abs(V[:, 2]) < 1e-9]
    np.testing.assert_allclose(face.mean(axis=0), 0.0, atol=1e-12)  # origin at its centre
    # fingers point along +x when open; flexing (velocity +1 DOFs) moves tips toward +z
    q1 = q0 + 0.2 * hand.dof_velocities
    T1 = hand.forward_kinematics(q1)[0]
    for f in ("ff", "mf", "rf", "lf"):
        i = hand.link_index(f"{f}distal")
        assert T[i, 0, 3] > 0.08
        assert point(T1[i], [0, 0, 0.026])[2] > point(T[i], [0, 0, 0.026])[2] + 0.01
    # the pad-side grids face +z when the fingers are straight
    P, N = hand.grid_points(np.eye(4), q0)
    for g, grid in enumerate(hand.grids):
        if not grid.name.startswith("th"):
            assert N[0, g, ..., 2].mean() > 0.8, grid.name  # faceted capsules
    assert 0.12 < hand.span < 0.25


def test_builtin_cached_and_custom_grids(tmp_path):
    assert load_hand("pr2") is load_hand("pr2")
    spec = tmp_path / "g.toml"
    spec.write_text(
        '[[grid]]\nname = "pad"\nlink = "l_finger_pad"\ncenter = [0, 0, 0]\n'
        "x_axis = [0.01, 0, 0]\ny_axis = [0, 0, 0.01]\nresolution = [5, 5]\n"
    )
    hand = load_hand("pr2", grids=spec)
    assert [g.name for g in hand.grids] == ["pad"] and hand.grids[0].points.shape == (5, 5, 3)
    assert len(load_hand("pr2").grids) == 2
