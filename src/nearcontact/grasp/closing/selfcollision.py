"""Hand self-collision of the closing: link pairs, pair distances, safe steps.

GraspIt! stops a link that touches another link of the hand as it stops one touching the
object. :func:`~nearcontact.grasp.closing.close_hand` does the same with
``self_collision=True`` (the default).

Pairs (:func:`self_pairs`, once per hand, cached)
    The *base* is the deepest link on the path from the root to every link a closing
    DOF (non-zero velocity) moves, with its ancestors (Shadow: forearm, wrist, palm;
    Barrett, PR2: the palm). A *finger* is the subtree of one child joint of the base
    link. Two links with geometry are a pair when

    * they belong to different fingers, or
    * one is a base link and the other a finger link,

    and none of these holds: one is the other's parent (adjacent links), they lie on one
    serial chain of one finger (one is an ancestor of the other), neither is ever moved
    by a closing DOF (nothing could bring them together).

Distance of a pair (:func:`pair_distance`)
    The smaller of the two one-sided distances: link ``A``'s samples
    (:class:`~.samples.HandSamples`, vertices and sharp edges included) against link
    ``B``'s mesh and ``B``'s samples against ``A``'s mesh, so features of either mesh
    are samples of the other side. Bounds first: the link's bounding sphere (over its
    vertices) against the other link's box (both ways, the larger); then per cluster its
    sphere against the other link's box, in the other link's frame. Clusters are refined
    best-first, smallest bound first, only while their bound is below the best value so
    far (and below ``cap``: a bound that cannot limit the step or touch is kept); a
    refined point gets its exact signed distance from the other link's exact grid
    (:class:`~nearcontact.geometry.exact.MeshGrid` ``lg``, built with the object's
    band), or its box distance beyond the band, or the band where its cell holds no
    candidates (farther than the band; a point deeper than the band inside the other
    link is not seen, which the initial rule below covers). The value is a lower bound
    of the sampled distance, exact when the pair is within the band.

Safe step (:func:`self_step`, once per iteration of the closing loop)
    Both links may move: a pair's step is ``(d - threshold / 2) / (v_A + v_B)`` with the
    links' speed bounds (``LoopWork.vl``; they bound every vertex and so the whole mesh),
    so neither link's samples cross half the threshold toward the other mesh in a step.
    A pair in which neither link moves is skipped. Each moving link of the pair gets the
    smaller of its step and the pair's, and its self distance ``LoopWork.ds``; the
    contact logic of :mod:`.advance` stops (or breaks away) the DOFs moving a link within
    the threshold exactly as for an object contact, with stop reason ``"self_contact"``
    when no stopping link touches the object, and without counting it as the first
    contact (``t_first_contact``, the near-contact configuration) nor reporting it among
    the contacts.

One clock
    DOF groups advance by their own steps (:mod:`.advance`), which is exact only while
    they cannot meet; groups with a pair between them are merged
    (:func:`coupled_groups`) so that every DOF keeps GraspIt!'s one closing clock.

At the start
    A pair within the threshold at the pre-shape (touching or interpenetrating meshes:
    the Shadow proximal phalanges sit inside the palm) is ignored for that grasp
    (``ClosingResult.self_ignored``): it cannot stop the hand at once.

Cost
    Per iteration two box tests per pair and, for pairs within reach, one transform and
    one box test per cluster and exact distances for the few clusters refined; the
    steps near another finger are limited by ``v_A + v_B``, so closings where fingers
    run side by side (Shadow) take more iterations. ``benchmarks/grasp.py`` measures it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from ...geometry.exact import aabb_distance, exact_signed
from .bounds import xform
from .constants import SKIP_FACTOR


class SelfCollision(NamedTuple):
    """The pairs as the kernels take them (link frame, metres)."""

    pairs: np.ndarray  #: (NP, 2) int64 link indices
    l_center: np.ndarray  #: (L, 3) bounding sphere centre of each link's samples
    l_radius: np.ndarray  #: (L,) its radius (0 for links without geometry)
    ignore: np.ndarray  #: (B, NP) bool: pair not checked in grasp b
    band: float  #: band of the links' exact grids (m)


class SelfWork(NamedTuple):
    """One thread's scratch arrays of :func:`pair_distance` / :func:`self_step`."""

    T: np.ndarray  #: (3, 4) relative pose
    cval: np.ndarray  #: (K,) cluster bounds (inf until its group is opened, and once refined)
    gval: np.ndarray  #: (G,) sample group bounds (inf once opened)
    gmin: np.ndarray  #: (n_groups,) smallest step of each DOF group so far
    pval: np.ndarray  #: (NP,) each pair's value at its last evaluation minus its motion since
    pv: np.ndarray  #: (NP,) each pair's speed bound at the last iteration


# ============================================================ pairs (Python side)
def _parents(hand) -> dict:
    kin = hand.kinematic_arrays
    return {int(kin.child[j]): int(kin.parent[j]) for j in range(hand.n_joints)}


def _path(parents: dict, li: int) -> list:
    """Links from the root to ``li`` (both included)."""
    out = [li]
    while out[-1] in parents:
        out.append(parents[out[-1]])
    return out[::-1]


def moved_links(hand) -> np.ndarray:
    """``(L,)`` bool: links some joint of a closing DOF (non-zero velocity) moves."""
    kin = hand.kinematic_arrays
    vel = np.asarray(hand.dof_velocities, float)
    closing = (kin.dof >= 0) & (vel[np.maximum(kin.dof, 0)] != 0)
    return (hand.ancestor_mask & closing[:, None]).any(axis=0)


def self_pairs(hand) -> np.ndarray:
    """``(NP, 2)`` int64 link pairs checked for self-collision (module docstring)."""
    parents = _parents(hand)
    moved = moved_links(hand)
    has = np.array([lk.mesh is not None and len(lk.mesh.faces) > 0 for lk in hand.links])
    paths = {li: _path(parents, li) for li in range(hand.n_links)}
    movers = [paths[li] for li in np.flatnonzero(moved)]
    if not movers:
        return np.zeros((0, 2), np.int64)
    depth = 0  # the deepest link common to every moved link's path: the base link
    while all(len(p) > depth + 1 for p in movers) and len({p[depth + 1] for p in movers}) == 1:
        depth += 1
    base = set(movers[0][: depth + 1])
    pairs = []
    for a in range(hand.n_links):
        for b in range(a + 1, hand.n_links):
            if not (has[a] and has[b]) or not (moved[a] or moved[b]):
                continue
            if parents.get(a) == b or parents.get(b) == a:
                continue  # adjacent
            if a in base and b in base:
                continue
            if a not in base and b not in base:
                if a in paths[b] or b in paths[a]:
                    continue  # one serial chain of one finger
            pairs.append((a, b))
    return np.asarray(pairs, np.int64).reshape(-1, 2)


def coupled_groups(pairs, dof_group, n_groups, link_group):
    """``(dof_group, n_groups, link_group)`` with the DOF groups that a pair of moving
    links joins merged into one (one closing clock); the inputs when none is."""
    parent = list(range(n_groups))

    def find(x):
        while parent[x] != x:
            x = parent[x]
        return x

    merged = False
    for a, b in np.asarray(pairs).reshape(-1, 2):
        ga, gb = int(link_group[a]), int(link_group[b])
        if ga >= 0 and gb >= 0 and find(ga) != find(gb):
            parent[max(find(ga), find(gb))] = min(find(ga), find(gb))
            merged = True
    if not merged:
        return dof_group, n_groups, link_group
    roots = sorted({find(g) for g in range(n_groups)})
    remap = np.array([roots.index(find(g)) for g in range(n_groups)] + [-1], np.int64)
    return remap[dof_group], len(roots), remap[link_group]


def link_spheres(hs) -> tuple[np.ndarray, np.ndarray]:
    """``(centres (L, 3), radii (L,))``: per link a sphere holding its samples (so its
    vertices and mesh)."""
    L = len(hs.has_mesh)
    ctr, rad = np.zeros((L, 3)), np.zeros(L)
    for li in range(L):
        p = hs.pts[hs.cl_start[hs.link_cl[li]] : hs.cl_start[hs.link_cl[li + 1]]]
        if len(p):
            ctr[li] = 0.5 * (p.min(axis=0) + p.max(axis=0))
            rad[li] = float(np.linalg.norm(p - ctr[li], axis=1).max())
    return ctr, rad


class SelfGeometry:
    """What self-collision derives from one hand (for the band of its grids): the pairs,
    the links' spheres and the merged DOF groups."""

    def __init__(self, hand, hg):
        self.hg = hg
        self.pairs = self_pairs(hand)
        self.l_center, self.l_radius = link_spheres(hg.samples)
        self.dof_group, self.n_groups, self.link_group = coupled_groups(
            self.pairs, hg.dof_group, hg.n_groups, hg.link_group
        )

    def bundle(self, ignore, band: float) -> SelfCollision:
        return SelfCollision(self.pairs, self.l_center, self.l_radius, ignore, float(band))


_SELF_CACHE: dict = {}


def self_geometry(hand, hg) -> SelfGeometry:
    """The cached :class:`SelfGeometry` of ``hand`` for its :class:`~.samples.HandGeometry`."""
    entry = _SELF_CACHE.get(id(hg))
    if entry is not None and entry.hg is hg:
        return entry
    geo = SelfGeometry(hand, hg)
    _SELF_CACHE[id(hg)] = geo
    return geo


def no_pairs(B: int, L: int) -> SelfCollision:
    """The bundle of a closing without self-collision."""
    return SelfCollision(
        np.zeros((0, 2), np.int64), np.zeros((L, 3)), np.zeros(L), np.zeros((B, 0), bool), 0.0
    )


# ========================================================================= kernels
@njit(cache=True)
def new_self_work(K, G, n_groups, NP):
    return SelfWork(
        np.empty((3, 4)), np.full(max(K, 1), np.inf), np.empty(max(G, 1)),
        np.empty(max(n_groups, 1)), np.full(max(NP, 1), -np.inf), np.zeros(max(NP, 1)),
    )  # fmt: skip


@njit(cache=True, inline="always")
def _rel_pose(T_hl, y, x, T):
    """``T = inv(T_hl[y]) @ T_hl[x]`` (top 3 x 4): link x's frame in link y's."""
    for r in range(3):
        for cc in range(3):
            acc = 0.0
            for m in range(3):
                acc += T_hl[y, m, r] * T_hl[x, m, cc]
            T[r, cc] = acc
        acc = 0.0
        for m in range(3):
            acc += T_hl[y, m, r] * (T_hl[x, m, 3] - T_hl[y, m, 3])
        T[r, 3] = acc


@njit(cache=True)
def _pair_bound(T_hl, a, c, sc, lg, T):
    """Lower bound of the distance of links ``a`` and ``c``: each one's sphere against the
    other's box, the larger of the two."""
    ctr = sc.l_center
    rad = sc.l_radius
    alo = lg.aabb_lo
    ahi = lg.aabb_hi
    _rel_pose(T_hl, c, a, T)
    x, y, z = xform(T, ctr, a)
    b1 = aabb_distance(x, y, z, alo, ahi, c) - rad[a]
    _rel_pose(T_hl, a, c, T)
    x, y, z = xform(T, ctr, c)
    b2 = aabb_distance(x, y, z, alo, ahi, a) - rad[c]
    return max(b1, b2)


@njit(cache=True)
def _cluster_exact(T, k, y, hs, lg, band, best):
    """Smallest distance of cluster ``k``'s points (mapped by ``T`` into link ``y``'s
    frame) to link ``y``'s mesh, or ``best`` if none is closer: exact within the band, a
    lower bound beyond."""
    pts = hs.pts
    cl_start = hs.cl_start
    alo = lg.aabb_lo
    ahi = lg.aabb_hi
    dk = best
    for m in range(cl_start[k], cl_start[k + 1]):
        px, py, pz = xform(T, pts, m)
        a = aabb_distance(px, py, pz, alo, ahi, y)
        if a >= dk:
            continue  # its distance is at least its box distance: it cannot be closer
        d = a
        if a <= band:
            found, de, _, _, _, _ = exact_signed(px, py, pz, lg, y)
            d = de if found else max(band, a)
        if d < dk:
            dk = d
    return dk


@njit(cache=True)
def _one_side(T_hl, x, y, hs, lg, band, best, cap, w):
    """Link ``x``'s samples against link ``y``'s mesh, best-first from ``best`` over
    sample groups, clusters and points (spheres against ``y``'s box first): returns the
    smaller of ``best`` and a lower bound of their distance that is exact when it is
    below ``cap`` and the band."""
    T = w.T
    cval = w.cval
    gval = w.gval
    cl_center = hs.cl_center
    cl_radius = hs.cl_radius
    gr_center = hs.gr_center
    gr_radius = hs.gr_radius
    gr_start = hs.gr_start
    alo = lg.aabb_lo
    ahi = lg.aabb_hi
    g0 = hs.link_gr[x]
    g1 = hs.link_gr[x + 1]
    _rel_pose(T_hl, y, x, T)
    for g in range(g0, g1):
        cx, cy, cz = xform(T, gr_center, g)
        gval[g] = aabb_distance(cx, cy, cz, alo, ahi, y) - gr_radius[g]
    stop = min(cap, band)
    result = best
    while True:
        gb = -1  # the unopened group and the open cluster of smallest bound
        gv = np.inf
        for g in range(g0, g1):
            if gval[g] < gv:
                gv = gval[g]
                gb = g
        kb = -1
        kv = np.inf
        for g in range(g0, g1):
            if gval[g] == np.inf:
                for k in range(gr_start[g], gr_start[g + 1]):
                    if cval[k] < kv:
                        kv = cval[k]
                        kb = k
        lo = min(gv, kv)
        if lo >= best:
            result = best
            break
        if lo >= stop:
            result = lo  # below best: kept (it cannot limit the step, or no exact value)
            break
        if gb >= 0 and gv <= kv:
            gval[gb] = np.inf  # open group gb
            for k in range(gr_start[gb], gr_start[gb + 1]):
                cx, cy, cz = xform(T, cl_center, k)
                cval[k] = aabb_distance(cx, cy, cz, alo, ahi, y) - cl_radius[k]
            continue
        best = _cluster_exact(T, kb, y, hs, lg, band, best)
        cval[kb] = np.inf
    for k in range(hs.link_cl[x], hs.link_cl[x + 1]):
        cval[k] = np.inf  # reset for the next call
    return result


@njit(cache=True)
def pair_distance(T_hl, a, c, hs, lg, sc, cap, w):
    """Distance of links ``a`` and ``c`` at link poses ``T_hl`` (L, 4, 4), any common
    frame: exact (at the samples of both) when below ``cap`` and the band, a lower bound
    otherwise (module docstring)."""
    band = sc.band
    lb = _pair_bound(T_hl, a, c, sc, lg, w.T)
    if lb > band or lb >= cap:
        return lb
    d = _one_side(T_hl, a, c, hs, lg, band, np.inf, cap, w)
    return _one_side(T_hl, c, a, hs, lg, band, d, cap, w)


@njit(cache=True)
def self_step(b, sc, hs, lg, lw, drive, w):
    """Self distances ``lw.ds`` of the moving links and their steps ``lw.taul`` lowered by
    every pair of grasp ``b`` (module docstring); True when a pair is within the
    threshold."""
    on = lw.on
    taul = lw.taul
    vl = lw.vl
    ds = lw.ds
    T_hl = lw.T_hl
    link_group = drive.link_group
    t_prev = lw.t_prev
    gmin = w.gmin
    pval = w.pval
    pv = w.pv
    pairs = sc.pairs
    ignore = sc.ignore
    thr = drive.thr
    band = sc.band
    half = 0.5 * thr
    for g in range(gmin.shape[0]):
        gmin[g] = np.inf
    for li in range(on.shape[0]):
        ds[li] = np.inf
        g = link_group[li]
        if on[li] and g >= 0 and taul[li] < gmin[g]:
            gmin[g] = taul[li]
    any_contact = False
    for p in range(pairs.shape[0]):
        a = pairs[p, 0]
        c = pairs[p, 1]
        if ignore[b, p] or not (on[a] or on[c]):
            continue
        v = (vl[a] if on[a] else 0.0) + (vl[c] if on[c] else 0.0)
        if v <= 0.0:
            continue
        g = link_group[a] if on[a] else link_group[c]
        # the last value minus the pair's motion since is a lower bound; a far pair
        # keeps it while it allows SKIP_FACTOR times the last step (as far clusters do)
        t_last = t_prev[max(g, 0)] if g >= 0 else np.inf
        d = pval[p] - pv[p] * t_last if t_last < np.inf else -np.inf
        pv[p] = v
        if not (d > band and d - half >= SKIP_FACTOR * t_last * v):
            # a value that allows the group's current step cannot limit it: not refined
            cap = max(thr, half + gmin[max(g, 0)] * v) if g >= 0 else np.inf
            d = pair_distance(T_hl, a, c, hs, lg, sc, cap, w)
        pval[p] = d
        tau = (d - half) / v
        for x in (a, c):
            if on[x]:
                taul[x] = min(taul[x], tau)
                ds[x] = min(ds[x], d)
                if link_group[x] >= 0:
                    gmin[link_group[x]] = min(gmin[link_group[x]], tau)
        if d <= thr:
            any_contact = True
    return any_contact


@njit(cache=True, parallel=True)
def pair_distance_kernel(T_hl, hs, lg, sc, out):
    """Per (grasp, pair): :func:`pair_distance` (no cap), ``T_hl`` (B, L, 4, 4) link
    poses, ``out`` (B, NP)."""
    K = hs.cl_radius.shape[0]
    G = hs.gr_radius.shape[0]
    pairs = sc.pairs
    for b in prange(out.shape[0]):
        w = new_self_work(K, G, 1, 1)
        Tb = T_hl[b]
        for p in range(pairs.shape[0]):
            out[b, p] = pair_distance(Tb, pairs[p, 0], pairs[p, 1], hs, lg, sc, np.inf, w)
