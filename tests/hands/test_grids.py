"""Grid specs, generate_grid and morph_points (paper section III-A)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from nearcontact.errors import GridSpecError, HandModelError
from nearcontact.hands.grids import GridSpec, generate_grid, morph_points
from nearcontact.hands.loading import builtin_grid_spec, load_hand
from nearcontact.hands.model import HandModel, Joint, Link


def test_generate_grid_cell_centres():
    c = np.array([0.1, -0.2, 0.3])
    x = np.array([0.04, 0.0, 0.0])
    y = np.array([0.0, 0.0, 0.02])
    P = generate_grid(c, x, y, (4, 5))
    assert P.shape == (4, 5, 3)
    for i in range(4):
        for j in range(5):
            u = (j + 0.5) / 5 - 0.5
            v = (i + 0.5) / 4 - 0.5
            np.testing.assert_allclose(P[i, j], c + u * x + v * y, atol=1e-15)
    np.testing.assert_allclose(P.reshape(-1, 3).mean(axis=0), c, atol=1e-15)
    # the cells tile the rectangle: outer centres are half a cell inside the edges
    assert P[0, 0, 0] == pytest.approx(c[0] - 0.02 + 0.004)
    assert P[-1, 0, 2] == pytest.approx(c[2] + 0.01 - 0.0025)


@pytest.mark.parametrize(
    "x, y, res, match",
    [
        ([0, 0, 0], [0, 1, 0], (3, 3), "x_axis has zero length"),
        ([1, 0, 0], [0, 0, 0], (3, 3), "y_axis has zero length"),
        ([1, 0, 0], [2, 0, 0], (3, 3), "parallel"),
        ([1, 0, 0], [0, 1, 0], (0, 3), "positive"),
        ([1, 0, 0], [0, 1, 0], (3, -1), "positive"),
    ],
)
def test_generate_grid_bad_input(x, y, res, match):
    with pytest.raises(GridSpecError, match=match):
        generate_grid([0, 0, 0], x, y, res)


def test_morph_points_box_exact():
    box = trimesh.creation.box(extents=(0.04, 0.02, 0.01))  # top face z = 0.005
    plane = generate_grid([0, 0, -0.02], [0.03, 0, 0], [0, 0.015, 0], (6, 7))  # plane below!
    P, N, valid = morph_points(plane, [0, 0, 1], box)
    assert valid.all()
    np.testing.assert_allclose(P[..., 2], 0.005, atol=1e-15)
    np.testing.assert_allclose(P[..., :2], plane[..., :2], atol=1e-15)
    np.testing.assert_allclose(N, np.broadcast_to([0, 0, 1.0], N.shape), atol=1e-15)
    # facing the other way lands on the bottom face
    P, N, _ = morph_points(plane, [0, 0, -1], box)
    np.testing.assert_allclose(P[..., 2], -0.005, atol=1e-15)
    np.testing.assert_allclose(N[..., 2], -1.0, atol=1e-15)


def test_morph_points_sphere_analytic():
    r = 0.02
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=r)
    plane = generate_grid([0, 0, 0.03], [0.02, 0, 0], [0, 0.02, 0], (9, 9))
    P, N, valid = morph_points(plane, [0, 0, 1], sphere)
    assert valid.all()
    z_true = np.sqrt(r**2 - plane[..., 0] ** 2 - plane[..., 1] ** 2)
    np.testing.assert_allclose(P[..., 2], z_true, atol=2e-5)  # faceted sphere
    _, dist, _ = trimesh.proximity.closest_point(sphere, P.reshape(-1, 3))
    assert dist.max() < 1e-12
    np.testing.assert_allclose(
        np.einsum("...i,...i", N, P / np.linalg.norm(P, axis=-1, keepdims=True)), 1.0, atol=5e-3
    )


def test_morph_points_inverted_winding_normals_still_outward():
    box = trimesh.creation.box(extents=(0.04, 0.02, 0.01))
    box.invert()
    plane = generate_grid([0, 0, 0], [0.03, 0, 0], [0, 0.015, 0], (3, 3))
    _, N, _ = morph_points(plane, [0, 0, 1], box)
    np.testing.assert_allclose(N[..., 2], 1.0)


def test_misses_error_or_flag():
    box = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    plane = generate_grid([0, 0, 0], [0.04, 0, 0], [0, 0.01, 0], (2, 4))  # half outside in x
    with pytest.raises(GridSpecError, match=r"grid 'wide'.*4 of 8 points miss"):
        morph_points(plane, [0, 0, 1], box, name="wide")
    P, N, valid = morph_points(plane, [0, 0, 1], box, on_miss="flag", name="wide")
    np.testing.assert_array_equal(valid, [[False, True, True, False]] * 2)
    np.testing.assert_allclose(P[~valid], plane[~valid])  # left on the plane
    np.testing.assert_allclose(P[valid][:, 2], 0.01)
    np.testing.assert_allclose(N[~valid], np.broadcast_to([0, 0, 1.0], N[~valid].shape))


GRID_TOML = """
resolution = [4, 6]
[[grid]]
name = "top"
link = "body"
center = [0.0, 0.0, 0.0]
x_axis = [0.02, 0.0, 0.0]
y_axis = [0.0, 0.01, 0.0]
[[grid]]
name = "side"
link = "body"
center = [0.02, 0.0, 0.0]
x_axis = [0.0, 0.01, 0.0]
y_axis = [0.0, 0.0, 0.005]
on_miss = "flag"
"""

GRID_YAML = """
resolution: [4, 6]
grids:
  - {name: top, link: body, center: [0, 0, 0], x_axis: [0.02, 0, 0], y_axis: [0, 0.01, 0]}
  - name: side
    link: body
    center: [0.02, 0, 0]
    x_axis: [0, 0.01, 0]
    y_axis: [0, 0, 0.005]
    on_miss: flag
"""


def one_link_hand(grids=None):
    links = [Link("base", trimesh.creation.box((0.01, 0.01, 0.01))),
             Link("body", trimesh.creation.box((0.03, 0.02, 0.01)))]  # fmt: skip
    joints = [Joint("j", "revolute", "base", "body", np.eye(4), [0, 0, 1], -1, 1, 0)]
    return HandModel("one", links, joints, ["d"], [[-1, 1]], grids=grids)


@pytest.mark.parametrize("suffix, text", [(".toml", GRID_TOML), (".yaml", GRID_YAML)])
def test_spec_files(tmp_path, suffix, text):
    path = tmp_path / f"spec{suffix}"
    path.write_text(text)
    spec = GridSpec.from_file(path)
    assert spec.names == ["top", "side"] and spec.resolution == (4, 6)
    hand = one_link_hand(grids=path)
    top, side = hand.grids
    assert top.points.shape == (4, 6, 3) and top.link_index == 1
    np.testing.assert_allclose(top.points[..., 2], 0.005)
    np.testing.assert_allclose(side.points[..., 0], 0.015)  # +x face of the body
    np.testing.assert_allclose(side.normals, np.broadcast_to([1.0, 0, 0], side.normals.shape))
    assert side.width == pytest.approx(0.01) and side.height == pytest.approx(0.005)
    assert hand.grid_valid.shape == (2, 4, 6) and hand.grid_valid.all()


def test_spec_from_list_and_equivalence(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text(GRID_TOML)
    dicts = GridSpec.from_file(path).to_dicts()
    a = one_link_hand(grids=path)
    b = one_link_hand(grids=dicts)
    for ga, gb in zip(a.grids, b.grids, strict=True):
        np.testing.assert_array_equal(ga.points, gb.points)


def base_grid(**kw):
    g = dict(name="g", link="body", center=[0, 0, 0], x_axis=[0.02, 0, 0], y_axis=[0, 0.01, 0])
    g.update(kw)
    return g


@pytest.mark.parametrize(
    "grid, match",
    [
        (base_grid(x_axis=[0, 0, 0]), "grid 'g'.*x_axis has zero length"),
        (base_grid(y_axis=[0.04, 0, 0]), "grid 'g'.*parallel"),
        (base_grid(resolution=[0, 20]), "grid 'g'.*positive"),
        (base_grid(resolution=[-3, 4]), "grid 'g'.*positive"),
        (base_grid(resolution=[2.5, 4]), "grid 'g'.*integers"),
        (base_grid(center=[0, 0]), "grid 'g'.*center"),
        (base_grid(on_miss="ignore"), "on_miss"),
        (base_grid(colour="red"), "unknown key"),
        (base_grid(direction=[1, 0, 0]), "direction lies in the grid plane"),
        ({"name": "g", "link": "body"}, "missing 'center'"),
    ],
)
def test_spec_validation(grid, match):
    with pytest.raises(GridSpecError, match=match):
        GridSpec([grid])


def test_spec_validation_collects_and_mixed_resolution():
    with pytest.raises(GridSpecError) as ei:
        GridSpec([base_grid(name="a", x_axis=[0, 0, 0]), base_grid(name="b", resolution=[0, 1])])
    assert len(ei.value.problems) == 2
    with pytest.raises(GridSpecError, match="share one resolution"):
        GridSpec([base_grid(name="a"), base_grid(name="b", resolution=[10, 10])])
    with pytest.raises(GridSpecError, match="duplicate grid names"):
        GridSpec([base_grid(), base_grid()])


def test_grid_on_unknown_link_and_meshless_link():
    with pytest.raises(GridSpecError, match="grid 'g': link 'nope' does not exist"):
        one_link_hand(grids=[base_grid(link="nope")])
    assert issubclass(GridSpecError, HandModelError)
    links = [Link("base"), Link("body", None)]
    joints = [Joint("j", "fixed", "base", "body", np.eye(4), [0, 0, 1])]
    with pytest.raises(GridSpecError, match="has no geometry"):
        HandModel("h", links, joints, [], np.zeros((0, 2)), grids=[base_grid()])


def test_miss_through_hand_names_grid():
    with pytest.raises(GridSpecError, match="grid 'g'.*miss"):
        one_link_hand(grids=[base_grid(x_axis=[0.1, 0, 0])])
    hand = one_link_hand(grids=[base_grid(x_axis=[0.1, 0, 0], on_miss="flag")])
    assert 0 < hand.grid_valid.sum() < 400


def test_bad_files(tmp_path):
    with pytest.raises(GridSpecError, match="does not exist"):
        GridSpec.from_file(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[[grid]\nname = ")
    with pytest.raises(GridSpecError, match="malformed TOML"):
        GridSpec.from_file(bad)
    bad = tmp_path / "bad.yaml"
    bad.write_text("grids: [unclosed")
    with pytest.raises(GridSpecError, match="malformed YAML"):
        GridSpec.from_file(bad)
    other = tmp_path / "spec.json"
    other.write_text("{}")
    with pytest.raises(GridSpecError, match="unknown format"):
        GridSpec.from_file(other)
    nogrid = tmp_path / "nogrid.toml"
    nogrid.write_text("resolution = [2, 2]\n")
    with pytest.raises(GridSpecError, match="'grid' or 'grids'"):
        GridSpec.from_file(nogrid)


@pytest.mark.parametrize("name, n_grids", [("barrett", 7), ("pr2", 2), ("shadow", 15)])
def test_builtin_grids_on_surface_with_outward_normals(name, n_grids):
    hand = load_hand(name)
    assert len(hand.grids) == n_grids
    assert len(GridSpec.from_file(builtin_grid_spec(name))) == n_grids
    for g in hand.grids:
        assert g.points.shape == g.normals.shape == (20, 20, 3)
        assert g.valid.all()
        mesh = hand.links[g.link_index].mesh
        assert mesh.is_watertight
        P = g.points.reshape(-1, 3)
        N = g.normals.reshape(-1, 3)
        _, dist, _ = trimesh.proximity.closest_point(mesh, P)
        assert dist.max() < 1e-9, g.name
        np.testing.assert_allclose(np.linalg.norm(N, axis=1), 1.0, atol=1e-12)
        eps = 2e-4
        # trimesh: signed distance positive inside
        assert (trimesh.proximity.signed_distance(mesh, P + eps * N) < 0).all(), g.name
        assert (trimesh.proximity.signed_distance(mesh, P - eps * N) > 0).all(), g.name
        # every normal points to the facing side of the grid
        assert (N @ g.spec.facing > 0.0).all(), g.name
