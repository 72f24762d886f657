"""Bad URDF / MJCF input: every problem is a HandModelError naming the offending element,
and a loader reports all the problems it finds together."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nearcontact.errors import HandModelError, InputShapeError, NearContactWarning
from nearcontact.hands.urdf import load_urdf

mujoco = pytest.importorskip("mujoco")
from nearcontact.hands.mjcf import load_mjcf  # noqa: E402


def _write(tmp_path: Path, text: str, name: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _urdf(tmp_path, body: str) -> Path:
    return _write(tmp_path, f'<robot name="bad">{body}</robot>', "bad.urdf")


def _mjcf(tmp_path, body: str) -> Path:
    return _write(tmp_path, f'<mujoco model="bad">{body}</mujoco>', "bad.xml")


_LIM = '<limit lower="0" upper="1" effort="1" velocity="1"/>'


def _problems(excinfo) -> list[str]:
    return excinfo.value.problems


# ---------------------------------------------------------------------------------------
# URDF
# ---------------------------------------------------------------------------------------


def test_urdf_malformed_xml(tmp_path):
    p = _write(tmp_path, '<robot name="x"><link name="a"></robot>', "bad.urdf")
    with pytest.raises(HandModelError, match="malformed XML") as ei:
        load_urdf(p)
    assert "bad.urdf" in str(ei.value) and "line 1" in str(ei.value)


def test_urdf_missing_file():
    with pytest.raises(HandModelError, match="not found"):
        load_urdf("/nonexistent/hand.urdf")


def test_urdf_missing_mesh_names_file_and_link(tmp_path):
    p = _urdf(
        tmp_path,
        '<link name="palm"><collision><geometry><mesh filename="meshes/nope.stl"/>'
        "</geometry></collision></link>",
    )
    with pytest.raises(HandModelError) as ei:
        load_urdf(p)
    (msg,) = _problems(ei)
    assert "link 'palm'" in msg and "meshes/nope.stl" in msg and "not found" in msg


def test_urdf_unreadable_mesh_file(tmp_path):
    (tmp_path / "junk.stl").write_bytes(b"this is not a mesh")
    p = _urdf(
        tmp_path,
        '<link name="palm"><collision><geometry><mesh filename="junk.stl"/>'
        "</geometry></collision></link>",
    )
    with pytest.raises(HandModelError) as ei:
        load_urdf(p)
    assert "link 'palm'" in _problems(ei)[0] and "junk.stl" in _problems(ei)[0]


def test_urdf_unknown_mimic_joint(tmp_path):
    p = _urdf(
        tmp_path,
        '<link name="a"/><link name="b"/>'
        f'<joint name="j" type="revolute"><parent link="a"/><child link="b"/>{_LIM}'
        '<mimic joint="ghost"/></joint>',
    )
    with pytest.raises(HandModelError) as ei:
        load_urdf(p)
    (msg,) = _problems(ei)
    assert "joint 'j'" in msg and "'ghost'" in msg and "unknown joint" in msg


def test_urdf_mimic_cycle(tmp_path):
    p = _urdf(
        tmp_path,
        '<link name="a"/><link name="b"/><link name="c"/>'
        f'<joint name="j1" type="revolute"><parent link="a"/><child link="b"/>{_LIM}'
        '<mimic joint="j2"/></joint>'
        f'<joint name="j2" type="revolute"><parent link="b"/><child link="c"/>{_LIM}'
        '<mimic joint="j1"/></joint>',
    )
    with pytest.raises(HandModelError, match="cycle") as ei:
        load_urdf(p)
    assert any("'j1'" in m and "'j2'" in m for m in _problems(ei))


def test_urdf_kinematic_cycle(tmp_path):
    p = _urdf(
        tmp_path,
        '<link name="root"/><link name="a"/><link name="b"/>'
        '<joint name="r" type="fixed"><parent link="root"/><child link="c"/></joint>'
        '<joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>'
        '<joint name="ba" type="fixed"><parent link="b"/><child link="a"/></joint>',
    )
    with pytest.raises(HandModelError) as ei:
        load_urdf(p)
    probs = _problems(ei)
    assert any("kinematic cycle" in m and "'a'" in m and "'b'" in m for m in probs)
    assert any("'c'" in m and "does not exist" in m for m in probs)


def test_urdf_link_with_two_parents(tmp_path):
    p = _urdf(
        tmp_path,
        '<link name="a"/><link name="b"/><link name="c"/>'
        '<joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>'
        '<joint name="cb" type="fixed"><parent link="c"/><child link="b"/></joint>',
    )
    with pytest.raises(HandModelError) as ei:
        load_urdf(p)
    assert any("'b'" in m and "'ab'" in m and "'cb'" in m for m in _problems(ei))


def test_urdf_no_links(tmp_path):
    with pytest.raises(HandModelError) as ei:
        load_urdf(_urdf(tmp_path, ""))
    assert any("no <link>" in m for m in _problems(ei))


def test_urdf_lower_greater_than_upper(tmp_path):
    p = _urdf(
        tmp_path,
        '<link name="a"/><link name="b"/>'
        '<joint name="elbow" type="revolute"><parent link="a"/><child link="b"/>'
        '<limit lower="1.5" upper="-0.5" effort="1" velocity="1"/></joint>',
    )
    with pytest.raises(HandModelError) as ei:
        load_urdf(p)
    (msg,) = _problems(ei)
    assert "joint 'elbow'" in msg and "1.5" in msg and "-0.5" in msg


def test_urdf_floating_joint_and_zero_axis_and_missing_limit(tmp_path):
    p = _urdf(
        tmp_path,
        '<link name="a"/><link name="b"/><link name="c"/><link name="d"/>'
        '<joint name="fl" type="floating"><parent link="a"/><child link="b"/></joint>'
        '<joint name="z" type="revolute"><parent link="a"/><child link="c"/>'
        f'<axis xyz="0 0 0"/>{_LIM}</joint>'
        '<joint name="nolim" type="prismatic"><parent link="a"/><child link="d"/></joint>',
    )
    with pytest.raises(HandModelError) as ei:
        load_urdf(p)
    probs = _problems(ei)
    assert any("'fl'" in m and "floating" in m for m in probs)
    assert any("'z'" in m and "axis" in m for m in probs)
    assert any("'nolim'" in m and "<limit>" in m for m in probs)


def test_urdf_unsupported_geometry_and_structure(tmp_path):
    p = _urdf(
        tmp_path,
        '<link name="a"><collision><geometry><capsule radius="1" length="2"/></geometry>'
        '</collision></link><link/><joint name="j" type="hinge"><parent link="a"/></joint>',
    )
    with pytest.raises(HandModelError) as ei:
        load_urdf(p)
    probs = _problems(ei)
    assert any("link 'a'" in m and "<capsule>" in m for m in probs)
    assert any("has no name" in m for m in probs)
    assert any("joint 'j'" in m and "'hinge'" in m for m in probs)
    assert any("joint 'j'" in m and "<child" in m for m in probs)


def test_urdf_bad_primitive_size(tmp_path):
    p = _urdf(
        tmp_path,
        '<link name="a"><collision><geometry><box size="0.1 0 0.1"/></geometry></collision></link>',
    )
    with pytest.raises(HandModelError) as ei:
        load_urdf(p)
    assert "link 'a'" in _problems(ei)[0] and "box" in _problems(ei)[0]


def test_urdf_collects_all_problems_together(tmp_path):
    p = _urdf(
        tmp_path,
        '<link name="a"><collision><geometry><mesh filename="m1.stl"/></geometry></collision>'
        '</link><link name="b"><collision><geometry><mesh filename="m2.stl"/></geometry>'
        "</collision></link>"
        '<joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
        '<limit lower="2" upper="1" effort="1" velocity="1"/><mimic joint="nobody"/></joint>',
    )
    with pytest.raises(HandModelError) as ei:
        load_urdf(p)
    probs = _problems(ei)
    assert len(probs) == 4, probs
    text = str(ei.value)
    for needle in ("m1.stl", "m2.stl", "'nobody'", "lower=2.0"):
        assert needle in text


def test_urdf_bad_options(tmp_path):
    p = _urdf(tmp_path, '<link name="a"/>')
    with pytest.raises(HandModelError, match="prefer"):
        load_urdf(p, prefer="both")
    with pytest.raises(InputShapeError, match="hand_frame"):
        load_urdf(p, hand_frame=np.eye(3))
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(InputShapeError, match="hand_frame"):
        load_urdf(p, hand_frame=bad)


# ---------------------------------------------------------------------------------------
# MJCF
# ---------------------------------------------------------------------------------------

_BODY = (
    '<worldbody><body name="a"><joint name="j" range="0 1"/><geom size="0.01"/></body></worldbody>'
)


def test_mjcf_malformed_xml(tmp_path):
    p = _write(tmp_path, "<mujoco><worldbody><body></worldbody></mujoco>", "bad.xml")
    with pytest.raises(HandModelError, match="malformed XML") as ei:
        load_mjcf(p)
    assert "bad.xml" in str(ei.value)


def test_mjcf_missing_mesh_names_file_and_body(tmp_path):
    p = _mjcf(
        tmp_path,
        '<compiler meshdir="assets"/><asset><mesh file="tip.obj"/></asset>'
        '<worldbody><body name="fingertip"><geom type="mesh" mesh="tip"/></body></worldbody>',
    )
    with pytest.raises(HandModelError) as ei:
        load_mjcf(p)
    (msg,) = _problems(ei)
    assert "tip.obj" in msg and "'fingertip'" in msg and "not found" in msg


def test_mjcf_unknown_joint_referenced(tmp_path):
    p = _mjcf(
        tmp_path,
        _BODY
        + '<equality><joint joint1="j" joint2="ghost"/></equality>'
        + '<tendon><fixed name="t"><joint joint="phantom" coef="1"/></fixed></tendon>'
        + '<actuator><position name="act" joint="spectre"/></actuator>',
    )
    with pytest.raises(HandModelError) as ei:
        load_mjcf(p)
    text = "\n".join(_problems(ei))
    assert "'ghost'" in text and "'phantom'" in text and "'spectre'" in text
    assert "tendon 't'" in text and "actuator 'act'" in text


def test_mjcf_lower_greater_than_upper(tmp_path):
    p = _mjcf(
        tmp_path,
        '<worldbody><body name="a"><joint name="knee" range="1 -1"/><geom size="0.01"/>'
        "</body></worldbody>",
    )
    with pytest.raises(HandModelError) as ei:
        load_mjcf(p)
    (msg,) = _problems(ei)
    assert "joint 'knee'" in msg and "lower 1 > upper -1" in msg


def test_mjcf_no_bodies(tmp_path):
    p = _mjcf(tmp_path, '<worldbody><geom type="plane" size="1 1 1"/></worldbody>')
    with pytest.raises(HandModelError) as ei:
        load_mjcf(p)
    assert any("no links" in m for m in _problems(ei))


def test_mjcf_collects_all_problems_together(tmp_path):
    p = _mjcf(
        tmp_path,
        '<asset><mesh file="a.stl"/><mesh file="b.stl"/></asset>'
        '<worldbody><body name="x"><joint name="j" range="2 1"/><geom type="mesh" mesh="a"/>'
        '<geom type="mesh" mesh="b"/></body></worldbody>'
        '<equality><joint joint1="j" joint2="nobody"/></equality>',
    )
    with pytest.raises(HandModelError) as ei:
        load_mjcf(p)
    assert len(_problems(ei)) == 4, _problems(ei)


def test_mjcf_compiler_error_is_wrapped(tmp_path):
    p = _mjcf(tmp_path, _BODY + "<bogus/>")
    with pytest.raises(HandModelError, match="MuJoCo cannot compile") as ei:
        load_mjcf(p)
    assert "bogus" in _problems(ei)[0]


def test_mjcf_free_and_ball_joints_refused(tmp_path):
    p = _mjcf(
        tmp_path,
        '<worldbody><body name="a"><freejoint name="fj"/><geom size="0.01"/>'
        '<body name="b"><joint name="bj" type="ball"/><geom size="0.01"/></body>'
        "</body></worldbody>",
    )
    with pytest.raises(HandModelError) as ei:
        load_mjcf(p)
    text = "\n".join(_problems(ei))
    assert "'fj'" in text and "free" in text and "'bj'" in text and "ball" in text


def test_mjcf_nonlinear_equality_refused(tmp_path):
    p = _mjcf(
        tmp_path,
        '<worldbody><body name="a"><joint name="j1" range="0 1"/><geom size="0.01"/>'
        '<body name="b"><joint name="j2" range="0 1"/><geom size="0.01"/></body></body>'
        '</worldbody><equality><joint name="quad" joint1="j2" joint2="j1" '
        'polycoef="0 1 0.5 0 0"/></equality>',
    )
    with pytest.raises(HandModelError) as ei:
        load_mjcf(p)
    (msg,) = _problems(ei)
    assert "quad" in msg and "'j2'" in msg and "not linear" in msg


def test_mjcf_unmapped_constraints_warn(tmp_path):
    p = _mjcf(
        tmp_path,
        '<worldbody><body name="a"><joint name="j1" range="0 1"/><geom size="0.01"/>'
        '<body name="b" pos="0 0 0.1"><joint name="j2" range="0 1"/><geom size="0.01"/>'
        "</body></body></worldbody>"
        '<tendon><fixed name="passive"><joint joint="j1" coef="1"/><joint joint="j2" coef="1"/>'
        "</fixed></tendon>"
        '<equality><connect body1="a" body2="b" anchor="0 0 0"/></equality>',
    )
    with pytest.warns(NearContactWarning) as rec:
        hand = load_mjcf(p)
    text = " ".join(str(w.message) for w in rec)
    assert "'passive'" in text and "connect" in text.lower()
    assert hand.dof_names == ["j1", "j2"]  # nothing coupled
