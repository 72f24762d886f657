"""Link samples of a hand: surface points in clusters and groups, their speed bounds, the
DOF groups, and the links' exact grids (built once per hand and band, cached).

Samples
    Per link with geometry: its mesh vertices, points every :data:`EDGE_SPACING` along
    its sharp edges and a seeded uniform surface sample (one point per
    :data:`SAMPLE_SPACING` squared of area, 200..1000), deduplicated, Morton-ordered and
    cut into clusters of :data:`CLUSTER_SIZE` points with a bounding sphere each;
    clusters are cut into groups of :data:`GROUP_SIZE` with a sphere holding theirs.
    ``spacing[l]`` (1.5 times the mean sample spacing, + 0.1 mm) bounds how far a point
    of the surface is from the nearest sample.

Speed bounds
    ``speed[j, k]``: metres per unit joint velocity that cluster ``k`` can move when
    joint ``j`` moves, i.e. its largest distance from the joint axis (the parent joint
    of its link; exact over the points) or from the joint origin bounded by the chain
    lengths (joints further up). Times ``|a_j| |v_dof|`` at run time.

DOF groups
    DOFs with a non-zero velocity that move a common link form one group; a group
    advances by one time step (:mod:`.advance`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import trimesh

from ...geometry.exact import MeshIndex, concat_mesh_grids, sharp_features
from .constants import (
    CLUSTER_SIZE,
    EDGE_SPACING,
    GROUP_SIZE,
    MAX_LINK_SAMPLES,
    MIN_LINK_SAMPLES,
    SAMPLE_SEED,
    SAMPLE_SPACING,
)


class HandSamples(NamedTuple):
    """The link samples as the kernels take them (link frame, metres).

    Link ``l`` owns clusters ``link_cl[l]:link_cl[l + 1]`` and groups
    ``link_gr[l]:link_gr[l + 1]``; cluster ``k`` owns points
    ``cl_start[k]:cl_start[k + 1]``, group ``g`` clusters ``gr_start[g]:gr_start[g + 1]``.
    """

    pts: np.ndarray  #: (P, 3) sample points
    cl_start: np.ndarray  #: (K + 1,) int64
    cl_center: np.ndarray  #: (K, 3) cluster sphere centres
    cl_radius: np.ndarray  #: (K,)
    link_cl: np.ndarray  #: (L + 1,) int64
    gr_start: np.ndarray  #: (G + 1,) int64
    gr_center: np.ndarray  #: (G, 3) group sphere centres
    gr_radius: np.ndarray  #: (G,)
    link_gr: np.ndarray  #: (L + 1,) int64
    spacing: np.ndarray  #: (L,) sample spacing bound per link
    has_mesh: np.ndarray  #: (L,) bool


def _morton_order(p: np.ndarray) -> np.ndarray:
    lo = p.min(axis=0)
    span = max(float((p.max(axis=0) - lo).max()), 1e-12)
    q = np.clip(((p - lo) / span * 1023).astype(np.int64), 0, 1023)
    code = np.zeros(len(p), np.int64)
    for bit in range(10):
        for ax in range(3):
            code |= ((q[:, ax] >> bit) & 1) << (3 * bit + ax)
    return np.argsort(code, kind="stable")


def _link_points(mesh, li: int):
    """Morton-ordered sample points of one link mesh and their spacing bound."""
    area = float(mesh.area)
    n = int(np.clip(area / SAMPLE_SPACING**2, MIN_LINK_SAMPLES, MAX_LINK_SAMPLES))
    s, _ = trimesh.sample.sample_surface(mesh, n, seed=SAMPLE_SEED + li)
    feats = sharp_features(mesh, EDGE_SPACING)
    p = np.concatenate([np.asarray(mesh.vertices), feats, s])
    p = np.unique(np.round(p, 12), axis=0)
    p = p[_morton_order(p)]
    return p, 1.5 * math.sqrt(area / len(p)) + 1e-4


def _spheres(points, starts):
    """Bounding spheres (centre of the box, radius) of ``points[starts[i]:starts[i+1]]``."""
    centers, radii = [], []
    for i in range(len(starts) - 1):
        chunk = points[starts[i] : starts[i + 1]]
        ctr = 0.5 * (chunk.min(axis=0) + chunk.max(axis=0))
        centers.append(ctr)
        radii.append(float(np.linalg.norm(chunk - ctr, axis=1).max()))
    return centers, radii


def build_samples(hand) -> tuple[HandSamples, np.ndarray]:
    """``(samples, cl_link)``: the :class:`HandSamples` of ``hand`` and each cluster's link."""
    L = hand.n_links
    pts, cl_start, cl_center, cl_radius, link_cl, cl_link = [], [0], [], [], [0], []
    spacing = np.zeros(L)
    has_mesh = np.zeros(L, bool)
    for li, lk in enumerate(hand.links):
        mesh = lk.mesh
        if mesh is None or len(mesh.faces) == 0:
            link_cl.append(link_cl[-1])
            continue
        has_mesh[li] = True
        p, spacing[li] = _link_points(mesh, li)
        base = sum(len(x) for x in pts)
        local = list(range(0, len(p), CLUSTER_SIZE)) + [len(p)]
        ctr, rad = _spheres(p, local)
        cl_center += ctr
        cl_radius += rad
        cl_start += [base + e for e in local[1:]]
        cl_link += [li] * len(ctr)
        pts.append(p)
        link_cl.append(len(cl_center))
    link_cl = np.asarray(link_cl, np.int64)
    cl_center = np.ascontiguousarray(np.asarray(cl_center).reshape(-1, 3))
    cl_radius = np.asarray(cl_radius, np.float64)
    # groups of GROUP_SIZE consecutive (Morton-ordered) clusters of one link, bounded by
    # a sphere holding the clusters' spheres (best-first distance search)
    gr_start, gr_center, gr_radius, link_gr = [0], [], [], [0]
    for li in range(L):
        for g0 in range(int(link_cl[li]), int(link_cl[li + 1]), GROUP_SIZE):
            g1 = min(g0 + GROUP_SIZE, int(link_cl[li + 1]))
            cc = cl_center[g0:g1]
            ctr = 0.5 * (cc.min(axis=0) + cc.max(axis=0))
            gr_center.append(ctr)
            gr_radius.append(float((np.linalg.norm(cc - ctr, axis=1) + cl_radius[g0:g1]).max()))
            gr_start.append(g1)
        link_gr.append(len(gr_center))
    samples = HandSamples(
        pts=np.ascontiguousarray(np.concatenate(pts) if pts else np.zeros((0, 3))),
        cl_start=np.asarray(cl_start, np.int64),
        cl_center=cl_center,
        cl_radius=cl_radius,
        link_cl=link_cl,
        gr_start=np.asarray(gr_start, np.int64),
        gr_center=np.ascontiguousarray(np.asarray(gr_center).reshape(-1, 3)),
        gr_radius=np.asarray(gr_radius, np.float64),
        link_gr=np.asarray(link_gr, np.int64),
        spacing=spacing,
        has_mesh=has_mesh,
    )
    return samples, np.asarray(cl_link, np.int64)


def _chains(hand) -> dict:
    """``{link: [joints from its parent joint up to the root]}``."""
    kin = hand.kinematic_arrays
    parent_joint = {int(kin.child[k]): k for k in range(hand.n_joints)}
    chains = {}
    for li in range(hand.n_links):
        chain, cur = [], li
        while cur in parent_joint:
            k = parent_joint[cur]
            chain.append(k)
            cur = int(kin.parent[k])
        chains[li] = chain
    return chains


def speed_bounds(hand, samples: HandSamples, cl_link: np.ndarray) -> np.ndarray:
    """``(K, J)`` speed bounds (module docstring), the kernels' layout."""
    joints = hand.joints
    dof = hand.kinematic_arrays.dof
    chains = _chains(hand)
    K = len(samples.cl_radius)
    R = np.zeros((hand.n_joints, K))
    for k in range(K):
        pk = samples.pts[samples.cl_start[k] : samples.cl_start[k + 1]]
        acc = float(np.linalg.norm(pk, axis=1).max())  # reach from the link frame origin
        chain = chains[int(cl_link[k])]
        for pos, jk in enumerate(chain):
            if pos > 0:
                # the translation of the joint below (chain[pos-1]) in jk's child frame
                below = joints[chain[pos - 1]]
                acc += float(np.linalg.norm(below.origin[:3, 3]))
                if below.type == "prismatic":
                    acc += max(abs(below.lower), abs(below.upper))
            jt = joints[jk].type
            if jt == "fixed" or dof[jk] < 0:
                continue
            if jt == "prismatic":
                R[jk, k] = 1.0
            elif pos == 0:
                a = np.asarray(joints[jk].axis, float)
                a = a / np.linalg.norm(a)
                R[jk, k] = float(np.linalg.norm(np.cross(a, pk), axis=1).max())
            else:
                R[jk, k] = acc
    return np.ascontiguousarray(R.T)


def dof_groups(hand) -> tuple[np.ndarray, int, np.ndarray]:
    """``(dof_group (D,), n_groups, link_group (L,))``; -1 for static DOFs / still links."""
    D, L = hand.n_dof, hand.n_links
    U = hand.ancestor_mask
    dof = hand.kinematic_arrays.dof
    moving_dof = np.asarray(hand.dof_velocities, float) != 0
    parent = list(range(D))

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    link_dofs = []
    for li in range(L):
        ds = sorted({int(dof[j]) for j in np.nonzero(U[:, li])[0] if dof[j] >= 0})
        ds = [d for d in ds if moving_dof[d]]
        link_dofs.append(ds)
        for d in ds[1:]:
            parent[find(d)] = find(ds[0])
    roots = sorted({find(d) for d in range(D) if moving_dof[d]})
    dof_group = np.array([roots.index(find(d)) if moving_dof[d] else -1 for d in range(D)])
    link_group = np.array([int(dof_group[ds[0]]) if ds else -1 for ds in link_dofs], np.int64)
    return dof_group.astype(np.int64), len(roots), link_group


class HandGeometry:
    """Everything the closing derives from one hand (for one band): samples, speed
    bounds, DOF groups, and the links' exact grids (the guard against object features,
    and the pair distances of hand self-collision, :mod:`.selfcollision`)."""

    def __init__(self, hand, band: float):
        self.hand = hand
        self.samples, cl_link = build_samples(hand)
        self.speed = speed_bounds(hand, self.samples, cl_link)
        self.dof_group, self.n_groups, self.link_group = dof_groups(hand)
        self.link_grid = concat_mesh_grids(
            [
                MeshIndex(lk.mesh, band) if self.samples.has_mesh[li] else None
                for li, lk in enumerate(hand.links)
            ]
        )


_HAND_CACHE: dict = {}


def hand_geometry(hand, band: float) -> HandGeometry:
    """The cached :class:`HandGeometry` of ``hand`` for ``band``."""
    key = (id(hand), round(band, 9))
    entry = _HAND_CACHE.get(key)
    if entry is not None and entry.hand is hand:
        return entry
    geo = HandGeometry(hand, band)
    _HAND_CACHE[key] = geo
    return geo
