"""SignedDistanceField: exactness against float64 brute force, analytic shapes, sign,
lookups, gradients, volume sizing and the file format."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import map_coordinates

from nearcontact.errors import InputShapeError, SDFError, SDFFileError, VolumeGrowWarning
from nearcontact.geometry.sdf import SDF_FORMAT_VERSION, SignedDistanceField, mesh_hash
from nearcontact.geometry.shapes import make_shape

H = 0.004  # coarse voxels keep the tests fast; exactness does not depend on it
T = 0.02


def _torus():
    return trimesh.creation.torus(major_radius=0.04, minor_radius=0.015)


def _union_boxes():
    a = trimesh.creation.box((0.08, 0.03, 0.03))
    b = trimesh.creation.box((0.03, 0.03, 0.08))
    b.apply_translation((0.025, 0.0, 0.025))
    u = trimesh.boolean.union([a, b])
    u.apply_translation(-u.center_mass)
    return u


MESHES = {
    "cube-m": lambda: make_shape("cube-m"),
    "box-l": lambda: make_shape("box-l"),
    "cylinder-m": lambda: make_shape("cylinder-m"),
    "cone-l": lambda: make_shape("cone-l"),
    "sphere-m": lambda: make_shape("sphere-m"),
    "ellipsoid-s": lambda: make_shape("ellipsoid-s"),
    "torus": _torus,
    "union-boxes": _union_boxes,
}


def brute_force_distance(mesh, points):
    """Unsigned float64 distance from each point to its closest triangle, all triangles."""
    tris = mesh.triangles
    out = np.empty(len(points))
    step = max(1, 400_000 // len(tris))
    for s in range(0, len(points), step):
        p = points[s : s + step]
        P = np.repeat(p, len(tris), axis=0)
        cp = trimesh.triangles.closest_point(np.tile(tris, (len(p), 1, 1)), P)
        out[s : s + step] = np.linalg.norm(cp - P, axis=1).reshape(len(p), -1).min(axis=1)
    return out


def voxel_centres(sdf, idx):
    return sdf.origin + np.asarray(idx) * sdf.voxel_size


@pytest.fixture(scope="module")
def fields():
    out = {}
    for name, make in MESHES.items():
        mesh = make()
        out[name] = (mesh, SignedDistanceField.from_mesh(mesh, voxel_size=H, truncation=T))
    return out


@pytest.mark.parametrize("name", list(MESHES))
def test_band_voxels_exact_against_brute_force(fields, name):
    mesh, sdf = fields[name]
    rng = np.random.default_rng(0)
    band = np.argwhere(np.abs(sdf.values) < sdf.truncation)
    assert len(band) > 100
    n = min(250, len(band), 600_000 // len(mesh.faces))
    sel = band[rng.choice(len(band), n, replace=False)]
    p = voxel_centres(sdf, sel)
    d = brute_force_distance(mesh, p)
    # sign from trimesh's own containment test (independent of our winding count)
    ref = np.where(mesh.contains(p), -d, d)
    got = sdf.values[tuple(sel.T)].astype(np.float64)
    np.testing.assert_allclose(got, ref, atol=1e-6, rtol=0)


@pytest.mark.parametrize("name", ["torus", "union-boxes", "cone-l", "sphere-m"])
def test_sign_correct_everywhere(fields, name):
    mesh, sdf = fields[name]
    rng = np.random.default_rng(1)
    idx = np.stack([rng.integers(0, n, 3000) for n in sdf.shape], axis=1)
    # include voxels of the object's bounding crop, most of the random ones are far away
    lo, hi = mesh.bounds
    near = rng.uniform(lo - 0.01, hi + 0.01, size=(3000, 3))
    idx = np.concatenate([idx, np.rint((near - sdf.origin) / sdf.voxel_size).astype(int)])
    v = sdf.values[tuple(idx.T)]
    p = voxel_centres(sdf, idx)
    keep = np.abs(v) > 1e-5  # the sign of a voxel on the surface is immaterial
    inside = mesh.contains(p[keep])
    np.testing.assert_array_equal(v[keep] < 0, inside)


def test_values_truncated_and_far_field_constant(fields):
    _, sdf = fields["torus"]
    assert sdf.values.dtype == np.float32
    assert np.abs(sdf.values).max() <= sdf.truncation + 1e-7
    # a corner of the volume is far outside: exactly +truncation
    assert sdf.values[0, 0, 0] == np.float32(sdf.truncation)
    assert sdf.values[-1, -1, -1] == np.float32(sdf.truncation)
    # the torus hole's centre is outside, 0.025 m from the surface (> truncation)
    assert sdf.query(np.zeros(3)) == pytest.approx(sdf.truncation, abs=1e-7)


def test_sphere_matches_analytic_distance():
    r = 0.04
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=r)
    sdf = SignedDistanceField.from_mesh(mesh, voxel_size=0.005, truncation=0.03, extent=0.2)
    idx = np.argwhere(np.abs(sdf.values) < sdf.truncation)
    p = voxel_centres(sdf, idx)
    analytic = np.linalg.norm(p, axis=1) - r
    # the faceted sphere lies inside the true one by at most its sagitta
    edge = mesh.edges_unique_length.max()
    sagitta = edge**2 / (8 * r) * 1.5
    assert np.abs(sdf.values[tuple(idx.T)] - analytic).max() < sagitta
    assert sagitta < 2e-5


def test_box_matches_analytic_distance(fields):
    mesh, sdf = fields["box-l"]
    half = np.array([0.060, 0.090, 0.130]) / 2
    idx = np.argwhere(np.abs(sdf.values) < sdf.truncation)
    p = voxel_centres(sdf, idx)
    q = np.abs(p) - half
    analytic = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    np.testing.assert_allclose(sdf.values[tuple(idx.T)], analytic, atol=1e-6, rtol=0)


def test_paper_default_volume():
    mesh = make_shape("cube-m")
    sdf = SignedDistanceField.from_mesh(mesh)
    assert sdf.shape == (240, 240, 240)
    assert sdf.voxel_size == 0.0025
    assert sdf.truncation == pytest.approx(0.03)
    assert sdf.memory_bytes == 240**3 * 4
    np.testing.assert_allclose(sdf.bounds, [[-0.29875] * 3, [0.29875] * 3], atol=1e-12)
    assert sdf.mesh_hash == mesh_hash(mesh)
    # the voxels nearest the cube's centre (0.03 m deep) are at +-h/2 on each axis
    assert sdf.query([0.0, 0.0, 0.0]) == pytest.approx(-(0.03 - 0.00125), abs=1e-7)
    assert sdf.query([0.04, 0.0, 0.0]) == pytest.approx(0.01, abs=1e-6)


def test_volume_follows_hand_span_rule():
    mesh = make_shape("box-l")  # extents 0.06 x 0.09 x 0.13
    span = 0.2
    sdf = SignedDistanceField.from_mesh(mesh, voxel_size=0.005, hand_span=span)
    reach = np.abs(mesh.bounds).max(axis=0)
    side = np.maximum(span, 2 * reach + span / 5)
    np.testing.assert_array_equal(sdf.shape, np.ceil(side / 0.005 - 1e-9).astype(int))
    assert sdf.truncation == pytest.approx(span / 20)
    # the grid is centred on the object frame's origin
    np.testing.assert_allclose(sdf.bounds[0], -sdf.bounds[1], atol=1e-12)


def test_object_larger_than_extent_grows_with_warning():
    mesh = make_shape("box-l")
    with pytest.warns(VolumeGrowWarning, match="grown along z"):
        sdf = SignedDistanceField.from_mesh(mesh, voxel_size=0.005, extent=(0.2, 0.2, 0.1))
    lo, hi = sdf.bounds
    assert np.all(lo <= mesh.bounds[0] - sdf.truncation)
    assert np.all(hi >= mesh.bounds[1] + sdf.truncation)
    assert sdf.shape[0] == 40  # the axes that fit keep their size
    # nothing was clipped: the top face is represented and its band is exact
    assert sdf.query([0.0, 0.0, 0.065 + 0.01]) == pytest.approx(0.01, abs=1e-6)


def test_rejects_open_mesh_and_bad_parameters():
    open_mesh = make_shape("cube-s")
    open_mesh.update_faces(np.arange(len(open_mesh.faces)) != 0)
    with pytest.raises(SDFError, match="watertight"):
        SignedDistanceField.from_mesh(open_mesh)
    with pytest.raises(InputShapeError, match="voxel_size"):
        SignedDistanceField.from_mesh(make_shape("cube-s"), voxel_size=0.0)
    with pytest.raises(InputShapeError, match="truncation"):
        SignedDistanceField.from_mesh(make_shape("cube-s"), truncation=-1.0)
    with pytest.raises(InputShapeError, match="extent"):
        SignedDistanceField.from_mesh(make_shape("cube-s"), extent=(0.1, 0.1))


# ------------------------------------------------------------------- lookups
def test_query_at_voxel_centres_returns_voxel_values(fields):
    _, sdf = fields["cone-l"]
    rng = np.random.default_rng(2)
    idx = np.stack([rng.integers(0, n, 500) for n in sdf.shape], axis=1)
    np.testing.assert_allclose(
        sdf.query(voxel_centres(sdf, idx)), sdf.values[tuple(idx.T)], atol=1e-7
    )


def test_query_matches_scipy_trilinear(fields):
    _, sdf = fields["torus"]
    rng = np.random.default_rng(3)
    p = rng.uniform(-0.07, 0.07, size=(5000, 3))
    coords = ((p - sdf.origin) / sdf.voxel_size).T
    ref = map_coordinates(sdf.values.astype(np.float64), coords, order=1, mode="nearest")
    np.testing.assert_allclose(sdf.query(p), ref, atol=1e-6)
    np.testing.assert_allclose(sdf.query(p.astype(np.float32)), ref, atol=1e-5)


@pytest.mark.parametrize("batch", [(), (7,), (2, 3, 4), (1, 5, 1, 2)])
def test_query_and_gradient_batch_shapes(fields, batch):
    _, sdf = fields["sphere-m"]
    rng = np.random.default_rng(4)
    p = rng.uniform(-0.05, 0.05, size=batch + (3,))
    flat = sdf.query(p.reshape(-1, 3))
    out = sdf.query(p)
    assert out.shape == batch and out.dtype == np.float32
    np.testing.assert_array_equal(out.reshape(-1), flat)
    g = sdf.gradient(p)
    assert g.shape == batch + (3,) and g.dtype == np.float32
    np.testing.assert_array_equal(g.reshape(-1, 3), sdf.gradient(p.reshape(-1, 3)))
    # lists and non-contiguous views are accepted too
    np.testing.assert_array_equal(sdf.query(p.tolist()), out)
    pt = np.asfortranarray(p.reshape(-1, 3))
    np.testing.assert_array_equal(sdf.query(pt), flat)


def test_points_outside_volume_are_clamped_and_masked(fields):
    _, sdf = fields["cube-m"]
    lo, hi = sdf.bounds
    inside_pt = np.array([0.0, 0.0, 0.031])
    far = np.array([[hi[0] + 1.0, 0.0, 0.031], [0.0, lo[1] - 0.5, 0.031], [0.0, 0.0, 5.0]])
    pts = np.vstack([inside_pt, far, [hi[0], 0.0, 0.0]])
    d, mask = sdf.query(pts, return_mask=True)
    np.testing.assert_array_equal(mask, [False, True, True, True, False])
    clamped = np.clip(pts, lo, hi)
    np.testing.assert_array_equal(d, sdf.query(clamped))
    assert d[0] == pytest.approx(0.001, abs=1e-6)


def test_non_finite_or_misshapen_points_rejected(fields):
    _, sdf = fields["cube-m"]
    for bad in ([0.0, np.nan, 0.0], [[0.0, 0.0, 0.0], [np.inf, 0.0, 0.0]]):
        with pytest.raises(InputShapeError, match="non-finite"):
            sdf.query(bad)
        with pytest.raises(InputShapeError, match="non-finite"):
            sdf.gradient(np.asarray(bad, dtype=np.float32))
    with pytest.raises(InputShapeError, match=r"\(\.\.\., 3\)"):
        sdf.query(np.zeros((4, 2)))


def test_gradient_is_unit_and_outward_on_sphere():
    r = 0.04
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=r)
    sdf = SignedDistanceField.from_mesh(mesh, voxel_size=0.0025, truncation=0.02, extent=0.16)
    rng = np.random.default_rng(5)
    u = rng.normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    radii = rng.uniform(r - 0.012, r + 0.012, size=(4000, 1))
    g = sdf.gradient(u * radii)
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, atol=1e-5)
    cos = np.sum(g * u, axis=1)
    assert cos.min() > 0.97 and np.median(cos) > 0.999
    # flat far field: the documented radial fallback
    far = np.array([[0.07, 0.0, 0.0], [0.0, -0.075, 0.0]])
    np.testing.assert_allclose(sdf.gradient(far), [[1, 0, 0], [0, -1, 0]], atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(
    st.tuples(*[st.floats(-0.06, 0.06) for _ in range(3)]),
    st.floats(1e-4, 2e-3),
)
def test_stepping_along_gradient_increases_distance(fields, p, step):
    # the interpolant is piecewise trilinear: moving a little along its gradient
    # cannot decrease it by more than the curvature of one cell allows
    _, sdf = fields["union-boxes"]
    p = np.asarray(p)
    g = sdf.gradient(p).astype(np.float64)
    assert sdf.query(p + step * g) >= sdf.query(p) - 0.2 * step


# --------------------------------------------------------------------- files
def test_save_load_round_trip(fields, tmp_path):
    mesh, sdf = fields["torus"]
    path = sdf.save(tmp_path / "torus.npz")
    back = SignedDistanceField.load(path)
    np.testing.assert_array_equal(back.values, sdf.values)
    np.testing.assert_array_equal(back.origin, sdf.origin)
    assert back.voxel_size == sdf.voxel_size
    assert back.truncation == sdf.truncation
    assert back.mesh_hash == mesh_hash(mesh) == sdf.mesh_hash
    with zipfile.ZipFile(path) as z:
        meta = json.loads(np.load(z.open("metadata.npy"), allow_pickle=False)[()])
    assert meta["format_version"] == SDF_FORMAT_VERSION
    assert {"package_version", "voxel_size", "origin", "truncation", "mesh_hash"} <= set(meta)
    # uncompressed files too, and the path is kept as given
    p2 = sdf.save(tmp_path / "plain.sdf", compress=False)
    assert p2.name == "plain.sdf"
    np.testing.assert_array_equal(SignedDistanceField.load(p2).values, sdf.values)


def test_corrupted_and_truncated_files_rejected(fields, tmp_path):
    _, sdf = fields["cube-m"]
    path = sdf.save(tmp_path / "cube.npz", compress=False)
    data = path.read_bytes()
    trunc = tmp_path / "truncated.npz"
    trunc.write_bytes(data[: len(data) // 2])
    with pytest.raises(SDFFileError, match="truncated.npz"):
        SignedDistanceField.load(trunc)
    flipped = bytearray(data)
    mid = len(flipped) // 2
    flipped[mid : mid + 8] = bytes(b ^ 0xFF for b in flipped[mid : mid + 8])
    bad = tmp_path / "flipped.npz"
    bad.write_bytes(bytes(flipped))
    with pytest.raises(SDFFileError, match="flipped.npz"):
        SignedDistanceField.load(bad)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(SDFFileError, match="garbage.npz"):
        SignedDistanceField.load(garbage)
    with pytest.raises(SDFFileError, match="does not exist"):
        SignedDistanceField.load(tmp_path / "missing.npz")


def test_other_format_version_rejected(fields, tmp_path):
    _, sdf = fields["cube-m"]
    meta = sdf._metadata()
    meta["format_version"] = SDF_FORMAT_VERSION + 1
    path = tmp_path / "future.npz"
    np.savez(path, values=sdf.values, metadata=np.array(json.dumps(meta)))
    with pytest.raises(SDFFileError, match=r"future.npz.*format version 2"):
        SignedDistanceField.load(path)
    other = tmp_path / "other.npz"
    np.savez(other, values=sdf.values)
    with pytest.raises(SDFFileError, match="other.npz.*not a nearcontact SDF"):
        SignedDistanceField.load(other)
