"""Tests of the MuJoCo shake test (nearcontact.sim), issue 8.

Trials here shake for 1-2 s instead of 15 s (the issue allows shorter durations in tests);
the full-length trial is exercised by benchmarks/physics.py and the slow test.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("mujoco")

import nearcontact  # noqa: E402
from nearcontact.conventions import make_transform  # noqa: E402
from nearcontact.errors import ConfigurationError, GraspError  # noqa: E402
from nearcontact.sim import (  # noqa: E402
    build_scene,
    decompose_convex,
    is_convex,
    shake_test,
)

# PR2 gripper: hand +z = approach, y = closing direction, pads 0.075 m out of the palm.
PAD = 0.075


def pr2_side(axis: str, offset: float = 0.0):
    """PR2 pose in the object frame: approach horizontally, pads centred on the COM.

    ``axis="y"``: approach along -x, squeeze the box's +-y faces; ``axis="x"``: approach
    along -y, squeeze the +-x faces. ``offset`` moves the palm back along the approach.
    """
    if axis == "y":
        R = np.stack([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]], axis=1)
        return make_transform(R, [PAD + offset, 0.0, 0.0])
    R = np.stack([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]], axis=1)
    return make_transform(R, [0.0, PAD + offset, 0.0])


@pytest.fixture(scope="module")
def pr2():
    return nearcontact.load_hand("pr2")


@pytest.fixture(scope="module")
def box():
    return nearcontact.load_object("box-m")  # 0.04 x 0.06 x 0.09 m


FAST = dict(duration=1.5, lift_time=0.6, hold_time=0.2, record_hz=20.0)
#: The PR2 gripper squeezes with 20 N (a real PR2 gripper is far stronger than a Barrett
#: finger): at the 5 N default (issue 17, chosen for the Barrett's contact penetration) the
#: 86 g box slips 15 mm in the pads while lifted (still held) and the torus pinched from
#: above is not lifted. At 15 N the torus pinch sat at the edge of the slip tolerance
#: (21.5 mm of slip under MuJoCo 4.0.1, 26.1 mm and "slipped" under 4.2.0); at 20 N it
#: slips 0.2 mm under both.
PR2_GRIP = dict(grip_force=20.0)


@pytest.mark.parametrize("axis,width", [("y", 0.06), ("x", 0.04)])
def test_pr2_holds_box_across_its_faces(pr2, box, axis, width):
    r = shake_test(pr2, box, pr2_side(axis), **FAST, **PR2_GRIP)
    assert r.success, r.summary()
    assert r.reason == "held"
    assert r.lifted and not np.isfinite(r.drop_time)
    assert r.contact_count > 0 and r.contact_count_closed > 0
    # the parallel gripper stops at the box width (soft contacts: < 3 mm squeeze)
    assert r.q_closed[0] == pytest.approx(width, abs=0.003)
    assert r.slip_distance < 0.005
    # the object really went up by the lift (10 cm) with the hand
    tr = r.trajectory
    rise = tr["object_pos"][-1, 2] - tr["object_pos"][0, 2]
    assert rise == pytest.approx(0.10, abs=0.01)


def test_pr2_closing_on_air_fails(pr2, box):
    T = pr2_side("y", offset=0.30)  # 30 cm away from the box
    r = shake_test(pr2, box, T, **FAST)
    assert not r.success
    assert r.reason == "no_contact"
    assert r.contact_count_closed == 0
    # the gripper closed all the way
    assert r.q_closed[0] == pytest.approx(pr2.dof_limits[0, 0], abs=0.002)


@pytest.mark.parametrize("kwargs", [dict(density=400.0 * 100), dict(mu=0.02)])
def test_too_heavy_for_the_friction_fails(pr2, box, kwargs):
    r = shake_test(pr2, box, pr2_side("y"), **FAST, **kwargs)
    assert not r.success, r.summary()
    assert r.reason in ("not_lifted", "dropped", "slipped")
    # the same grasp holds at the default density and friction
    assert shake_test(pr2, box, pr2_side("y"), **FAST).success


def test_mass_from_volume_and_density(pr2, box):
    scene = build_scene(pr2, box, pr2_side("y"), density=1000.0)
    assert scene.object_mass == pytest.approx(0.04 * 0.06 * 0.09 * 1000.0, rel=1e-6)
    mujoco = pytest.importorskip("mujoco")
    assert scene.model.body_mass[scene.object_body] == pytest.approx(scene.object_mass, rel=1e-6)
    # the object rests on the table: its lowest point at z = 0
    d = scene.make_data()
    mujoco.mj_forward(scene.model, d)
    assert d.xpos[scene.object_body][2] == pytest.approx(0.045, abs=1e-9)


def test_simulated_closing_stops_where_kinematic_closing_stops(pr2, box):
    """Tolerance: 3 mm of PR2 gap (the soft contacts let the pads sink ~1 mm per side
    under the 15 N squeeze; the kinematic closing stops at a 0.2 mm threshold)."""
    from nearcontact.grasp.closing import close_hand

    for T in (pr2_side("y"), pr2_side("x")):
        kin = close_hand(pr2, box, T)
        scene = build_scene(pr2, box, T, free_object=False)
        r = shake_test(pr2, box, T, scene=scene, record_hz=0)
        assert r.reason == "fixed_object" and r.stalled
        assert r.q_closed[0] == pytest.approx(float(np.asarray(kin.q)[0, 0]), abs=0.003)


def test_barrett_closing_matches_kinematic_closing():
    """Barrett around a fixed cylinder: each finger's DOF within 0.1 rad of close_hand
    (contact softness ~1-3 mm at a 70-125 mm finger; the breakaway distal links wrap in
    both)."""
    from nearcontact.grasp.closing import close_hand
    from nearcontact.grasp.paper_grasps import paper_grasp_set

    hand = nearcontact.load_hand("barrett")
    mesh = nearcontact.load_object("cylinder-m")
    gs = paper_grasp_set(hand, {"cylinder-m": mesh}, orientations=[("nominal", None, 0.0)])
    T = gs.T_object_hand[gs.translation_index.tolist().index(4)]
    kin = close_hand(hand, mesh, T)
    scene = build_scene(hand, mesh, T, free_object=False)
    r = shake_test(hand, mesh, T, scene=scene, record_hz=0)
    assert r.stalled
    # compare the proximal joints: with breakaway the kinematic DOF value keeps driving
    # the distal joint after the proximal froze, while q_closed is read off the proximal
    for f in (1, 2, 3):
        jp = hand.joint_index(f"f{f}_proximal_joint")
        sim_prox = hand.joints[jp].multiplier * r.q_closed[f] + hand.joints[jp].offset
        assert sim_prox == pytest.approx(float(kin.joint_values[0, jp]), abs=0.1)


def test_same_seed_same_outcome(pr2, box):
    kw = dict(FAST, noise_xyz=0.003, noise_rpy=0.03)
    a = shake_test(pr2, box, pr2_side("y"), seed=7, **kw)
    b = shake_test(pr2, box, pr2_side("y"), seed=7, **kw)
    c = shake_test(pr2, box, pr2_side("y"), seed=8, **kw)
    assert a.success == b.success and a.reason == b.reason
    np.testing.assert_array_equal(a.T_object_hand, b.T_object_hand)
    np.testing.assert_array_equal(a.q_closed, b.q_closed)
    np.testing.assert_array_equal(a.final_object_offset, b.final_object_offset)
    np.testing.assert_array_equal(a.trajectory["qpos"], b.trajectory["qpos"])
    assert not np.array_equal(a.T_object_hand, c.T_object_hand)


def _torus():
    import trimesh

    m = trimesh.creation.torus(
        major_radius=0.05, minor_radius=0.02, major_sections=20, minor_sections=10
    )
    return nearcontact.load_object(m)


def test_nonconvex_mesh_is_decomposed():
    torus = _torus()
    assert not is_convex(torus)
    assert is_convex(nearcontact.load_object("cylinder-m"))
    pieces, method = decompose_convex(torus)
    assert method in ("coacd", "vhacd")
    assert len(pieces) > 1
    for p in pieces:
        assert is_convex(p, 1e-6)
    # the pieces cover the torus without filling its hole: the centre is in no piece
    centre = np.zeros((1, 3))
    assert not any(p.contains(centre)[0] for p in pieces)
    total = sum(p.volume for p in pieces)
    assert 0.8 * torus.volume < total < 1.5 * torus.volume
    # the single hull would fill the hole
    assert torus.convex_hull.contains(centre)[0]


def test_nonconvex_object_simulates_without_blowup(pr2):
    """PR2 pinches the torus ring from above: decomposed collision, bounded energy."""
    torus = _torus()
    R = np.stack([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]], axis=1)  # y_h = +x
    T = make_transform(R, [0.05, 0.0, PAD + 0.004])
    r = shake_test(pr2, torus, T, **FAST, **PR2_GRIP)
    assert r.decomposition in ("coacd", "vhacd")
    assert r.reason != "unstable"
    assert r.max_object_speed < 1.0  # the lift and shake move it at ~0.2 m/s
    assert r.max_kinetic_energy < 0.5 * r.object_mass * 1.0**2
    assert r.max_penetration < 0.005
    assert r.success, r.summary()
    # nothing fell into the hole of a filled hull: the object rests on the table at 2 cm
    assert r.trajectory["object_pos"][0, 2] == pytest.approx(0.02, abs=0.002)


def test_bad_inputs_raise_typed_errors(pr2, box):
    with pytest.raises(ConfigurationError, match="q0"):
        build_scene(pr2, box, pr2_side("y"), q0=[0.1, 0.2])
    with pytest.raises(ConfigurationError, match="mu"):
        build_scene(pr2, box, pr2_side("y"), mu=-1.0)
    with pytest.raises(ConfigurationError, match="T_object_hand"):
        build_scene(pr2, box, np.eye(3))
    with pytest.raises(GraspError, match="HandModel"):
        build_scene("pr2", box, pr2_side("y"))
    with pytest.raises(ConfigurationError, match="shake_axis"):
        shake_test(pr2, box, pr2_side("y"), shake_axis="w")
    with pytest.raises(ConfigurationError, match="decomposition"):
        decompose_convex(box, "foo")


def test_result_is_json_serialisable(pr2, box):
    r = shake_test(pr2, box, pr2_side("y"), duration=0.2, lift_time=0.3, hold_time=0.1)
    d = json.loads(json.dumps(r.as_dict(), default=float))
    assert d["success"] == r.success and d["reason"] == r.reason
    assert "trajectory" not in d
    assert r.label == int(r.success)


def test_cli_shake_runs_one_trial(capsys):
    from nearcontact.cli import main

    rc = main(
        [
            "shake",
            "--hand",
            "pr2",
            "--object",
            "box-m",
            "--pose",
            str(PAD),
            "0",
            "0",
            "0",
            "-1.5707963267948966",
            "0",
            "--duration",
            "0.5",
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["success"] and out["hand"] == "pr2"


@pytest.mark.slow
def test_barrett_full_length_trial_on_a_cylinder():
    from nearcontact.grasp.paper_grasps import paper_grasp_set

    hand = nearcontact.load_hand("barrett")
    mesh = nearcontact.load_object("cylinder-m")
    gs = paper_grasp_set(hand, {"cylinder-m": mesh}, orientations=[("nominal", None, 0.0)])
    T = gs.T_object_hand[gs.translation_index.tolist().index(4)]
    r = shake_test(hand, mesh, T, duration=15.0)
    assert r.success, r.summary()
    assert r.sim_time > 15.0


# A table-aware top-down power grasp of cylinder-m planned by `nearcontact plan --metric
# expected-eps --table` (expected eps 0.114, the fingers touching after < 0.2 rad): the
# grasp whose 8-15 mm of contact penetration at the former defaults issue 17 reported.
TOP_DOWN_CYLINDER = (
    np.array(
        [
            [-0.29289, -0.954363, -0.058359, 0.001567],
            [-0.954336, 0.295544, -0.043541, 0.014106],
            [0.058801, 0.042941, -0.997346, 0.103494],
            [0.0, 0.0, 0.0, 1.0],
        ]
    ),
    np.array([0.324505, 0.0, 0.0, 0.0]),
)
#: the physics of the datasets labelled before issue 17
LEGACY_PHYSICS = dict(
    grip_force=15.0, contact_timeconst=0.02, noslip_iterations=0, speed_limited=False
)


def test_penetration_stays_under_2mm_on_a_planned_barrett_grasp():
    """Default physics: the fingers squeeze a 0.1 kg cylinder without sinking into it
    (< 2 mm while closing, lifting and shaking) and hold it; the former defaults sank
    > 5 mm on the same grasp."""
    hand = nearcontact.load_hand("barrett")
    mesh = nearcontact.load_object("cylinder-m")
    T, q0 = TOP_DOWN_CYLINDER
    r = shake_test(hand, mesh, T, q0, duration=3.0, record_hz=0)
    assert r.object_mass == pytest.approx(0.10, abs=0.005)
    assert r.max_penetration < 0.002, r.summary()
    assert r.success, r.summary()
    old = shake_test(hand, mesh, T, q0, duration=3.0, record_hz=0, **LEGACY_PHYSICS)
    assert old.max_penetration > 0.005, old.summary()


def test_released_finger_does_not_outrun_its_motor():
    """Speed-limited closing: no hand joint moves much faster than its closing speed
    (1 rad/s) while closing; the former ramp let a finger spring ahead once the object
    it was blocked by moved away."""
    hand = nearcontact.load_hand("barrett")
    mesh = nearcontact.load_object("cylinder-m")
    T, q0 = TOP_DOWN_CYLINDER

    def peak_closing_speed(**kw):
        r = shake_test(hand, mesh, T, q0, duration=0.5, record_hz=50.0, **kw)
        tr = r.trajectory
        close = tr["phase"] == 1  # PHASES: settle, close, ...
        q, t = tr["q"][close][:, 1:], tr["t"][close]
        return float(np.max(np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None]))

    assert peak_closing_speed() < 2.0
    assert peak_closing_speed(**LEGACY_PHYSICS) > 2.0
