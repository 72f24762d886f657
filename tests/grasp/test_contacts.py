"""Tests of the Contacts container and the patch-merging rule."""

from __future__ import annotations

import numpy as np
import pytest

from nearcontact.errors import GraspError, InputShapeError
from nearcontact.grasp.contacts import Contacts, GraspInputError, merge_patches


def _brute_force_labels(points, normals, link, radius, cos_max):
    """Independent single linkage: union-find over all O(n^2) pairs."""
    n = len(points)
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if (
                link[i] == link[j]
                and np.linalg.norm(points[i] - points[j]) <= radius
                and normals[i] @ normals[j] >= cos_max
            ):
                parent[find(i)] = find(j)
    return np.array([find(i) for i in range(n)])


def _same_partition(a, b):
    # a and b induce the same partition iff the pair (a_i, b_i) is a bijection
    pairs = set(zip(a.tolist(), b.tolist(), strict=True))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


def test_contacts_validation_and_normalisation():
    c = Contacts([[0, 0, 0], [1, 0, 0]], [[0, 0, 2], [0, -3, 0]], [0, 1])
    assert np.allclose(c.normals, [[0, 0, 1], [0, -1, 0]])
    assert c.distance.tolist() == [0.0, 0.0] and c.link.dtype == np.int64
    assert len(c) == 2 and c.links.tolist() == [0, 1]
    assert c.for_link(1) == c[[1]]
    assert Contacts.concatenate([c[[0]], c[[1]]]) == c
    assert len(Contacts.empty()) == 0
    with pytest.raises(GraspInputError, match=r"normals\[1\]"):
        Contacts([[0, 0, 0], [1, 0, 0]], [[0, 0, 1], [0, 0, 0]], [0, 0])
    with pytest.raises(GraspError):  # also an InputShapeError
        Contacts([[0, 0, np.nan]], [[0, 0, 1]], [0])
    with pytest.raises(InputShapeError, match="link"):
        Contacts([[0, 0, 0]], [[0, 0, 1]], [0, 1])
    with pytest.raises(GraspInputError, match="distance"):
        Contacts([[0, 0, 0]], [[0, 0, 1]], [0], distance=[np.inf])
    assert not c.points.flags.writeable


def test_merge_two_clusters_one_link():
    r = 0.005
    a = np.array([[0, 0, 0], [0.002, 0, 0], [0, 0.002, 0]], float)
    b = a + [0.05, 0, 0]
    pts = np.vstack([a, b])
    n = np.tile([0, 0, -1.0], (6, 1))
    c = Contacts(pts, n, np.zeros(6, int), distance=[1e-4, 0, 2e-4, 3e-4, 1e-4, 5e-5])
    m, labels = merge_patches(c, radius=r, return_labels=True)
    assert len(m) == 2 and labels.tolist() == [0, 0, 0, 1, 1, 1]
    # flat patch: the patch point is the centroid (already on the plane z = 0)
    assert np.allclose(m.points[0], a.mean(axis=0)) and np.allclose(m.points[1], b.mean(axis=0))
    assert np.allclose(m.normals, [[0, 0, -1]] * 2)
    assert m.distance.tolist() == [0.0, 5e-5]  # smallest member gap


def test_single_linkage_chains_and_links_separate():
    r = 0.005
    chain = np.stack([np.arange(6) * 0.004, np.zeros(6), np.zeros(6)], axis=1)  # 4 mm steps
    n = np.tile([0, 0, -1.0], (6, 1))
    m = merge_patches(Contacts(chain, n, np.zeros(6, int)), radius=r)
    assert len(m) == 1  # ends are 20 mm apart, still one patch
    m2 = merge_patches(Contacts(chain, n, np.zeros(6, int)), radius=0.003)
    assert len(m2) == 6
    # identical points on two links stay separate, ordered by link
    pts = np.zeros((2, 3))
    m3 = merge_patches(Contacts(pts, [[0, 0, 1], [0, 0, 1]], [3, 1]), radius=r)
    assert m3.link.tolist() == [1, 3]


def test_opposite_normals_are_not_merged():
    # a thin plate pinched by one link from both sides
    pts = np.array([[0, 0, 0.001], [0, 0, -0.001]])
    nrm = np.array([[0, 0, -1.0], [0, 0, 1.0]])
    m = merge_patches(Contacts(pts, nrm, [0, 0]), radius=0.005)
    assert len(m) == 2
    m_all = merge_patches(Contacts(pts, nrm, [0, 0]), radius=0.005, max_angle=np.pi)
    assert len(m_all) == 1
    # degenerate mean normal falls back to the member nearest to the centroid
    assert np.isclose(np.linalg.norm(m_all.normals[0]), 1.0)


def test_curved_patch_projected_onto_mesh_and_plane():
    import trimesh

    R = 0.04
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=R)
    rng = np.random.default_rng(0)
    d = np.array([0, 0, 1.0]) + rng.normal(scale=0.05, size=(8, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = R * d
    c = Contacts(pts, -d, np.zeros(8, int))
    m = merge_patches(c, radius=0.02, mesh=sphere)
    assert len(m) == 1
    # on the (faceted) sphere surface
    assert abs(np.linalg.norm(m.points[0]) - R) < 2e-4
    assert np.allclose(m.normals[0], -d.mean(0) / np.linalg.norm(d.mean(0)))
    # without a mesh: on the tangent plane of the member nearest to the centroid
    m2 = merge_patches(c, radius=0.02)
    k = np.argmin(np.linalg.norm(pts - pts.mean(0), axis=1))
    assert abs((m2.points[0] - pts[k]) @ m2.normals[0]) < 1e-12


def test_labels_match_brute_force_single_linkage():
    rng = np.random.default_rng(3)
    n = 60
    pts = rng.uniform(-0.02, 0.02, size=(n, 3))
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    link = rng.integers(0, 3, size=n)
    c = Contacts(pts, nrm, link)
    for radius, angle in ((0.008, np.pi / 3), (0.012, np.pi / 2), (0.0, np.pi)):
        m, labels = merge_patches(c, radius=radius, max_angle=angle, return_labels=True)
        ref = _brute_force_labels(pts, nrm, link, radius, np.cos(angle) - 1e-12)
        assert _same_partition(labels, ref)
        assert len(m) == len(set(ref.tolist()))
        for k in range(len(m)):  # every patch keeps its members' link
            assert set(link[labels == k].tolist()) == {m.link[k]}


def test_merge_edge_cases():
    m, labels = merge_patches(Contacts.empty(), return_labels=True)
    assert len(m) == 0 and labels.shape == (0,)
    with pytest.raises(GraspError, match="radius"):
        merge_patches(Contacts.empty(), radius=-1.0)
    with pytest.raises(GraspError, match="Contacts"):
        merge_patches(np.zeros((3, 3)))
