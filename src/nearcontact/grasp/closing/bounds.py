"""Link distances to the object: lower bounds from the TSDF, exact within the band.

A point's bound is the larger of its distance to the object's bounding box and the TSDF
lower bound (:func:`nearcontact.geometry.exact.tsdf_lower_bound`); a point whose bounds
are both within the band gets its exact distance when its cluster is *refined*. A
cluster's bound is its centre's bound minus its radius beyond the band, else the
minimum of its points' bounds. Two searches use them:

* :func:`link_step` (the closing): the link's distance and the largest safe time step,
  refining clusters only as far as the contact decision and the step need;
* :func:`link_distance` (:func:`~nearcontact.grasp.closing.link_distances`): the link's
  distance by a best-first search over groups and clusters.

Both check the object's sharp features against the link's exact grid
(:func:`features_near`) when the link is within ``band + spacing`` of the object.
The kernels take the bundles :class:`~.samples.HandSamples` (``hs``), :class:`ObjectArrays`
(``ob``), the object's :class:`~nearcontact.geometry.exact.MeshGrid` (``og``, one mesh)
and the links' (``lg``, one mesh per link).
"""

from __future__ import annotations

import weakref
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from ...geometry.exact import (
    MeshIndex,
    aabb_distance,
    exact_signed,
    sharp_features,
    tsdf_bound_at,
    tsdf_bound_of,
    tsdf_lower_bound,
)
from .constants import BAND_MARGIN, CLUSTER_FINAL, CLUSTER_PENDING, EDGE_SPACING


class ObjectArrays(NamedTuple):
    """The object as the kernels take it: a :class:`~nearcontact.geometry.exact.TsdfBound`
    (its first four fields) with the band and the sharp features."""

    values: np.ndarray  #: (nx, ny, nz) float32 TSDF
    origin: np.ndarray  #: (3,)
    inv_h: float  #: 1 / voxel size
    eps: float  #: TSDF interpolation bound (m)
    band: float  #: exact distances within this of the surface (m)
    features: np.ndarray  #: (n, 3) sharp feature points (object frame)


class ObjectGeometry:
    """Everything the closing derives from one prepared object (arrays only)."""

    def __init__(self, prepared):
        tb = tsdf_bound_of(prepared.sdf)
        band = tb.eps + BAND_MARGIN
        self.arrays = ObjectArrays(*tb, band, sharp_features(prepared.mesh, EDGE_SPACING))
        self.grid = MeshIndex(prepared.mesh, band).grid
        self.band = band


_OBJECT_CACHE: dict = {}  # id(prepared) -> (weakref to it, ObjectGeometry)


def object_geometry(obj):
    """``(prepared object, ObjectGeometry)``, cached for as long as the object lives."""
    from ...geometry.prepared import as_prepared

    obj = as_prepared(obj)
    entry = _OBJECT_CACHE.get(id(obj))
    if entry is not None and entry[0]() is obj:
        return obj, entry[1]
    geo = ObjectGeometry(obj)  # holds arrays only, never the object: the entry dies with it
    _OBJECT_CACHE[id(obj)] = (weakref.ref(obj), geo)
    weakref.finalize(obj, _drop_object, id(obj), geo)
    return obj, geo


def _drop_object(key: int, geo) -> None:
    entry = _OBJECT_CACHE.get(key)
    if entry is not None and entry[1] is geo:
        del _OBJECT_CACHE[key]


# ========================================================================= points
@njit(cache=True, inline="always")
def xform(T, pts, m):
    """Point ``m`` of ``pts`` mapped by the 3 x 4 transform ``T``."""
    p0 = pts[m, 0]
    p1 = pts[m, 1]
    p2 = pts[m, 2]
    x = T[0, 0] * p0 + T[0, 1] * p1 + T[0, 2] * p2 + T[0, 3]
    y = T[1, 0] * p0 + T[1, 1] * p1 + T[1, 2] * p2 + T[1, 3]
    z = T[2, 0] * p0 + T[2, 1] * p1 + T[2, 2] * p2 + T[2, 3]
    return x, y, z


@njit(cache=True, inline="always")
def pose_3x4(T_oh, b, T_hl, li, T):
    """T = T_oh[b] @ T_hl[li] (top 3 x 4)."""
    for r in range(3):
        for cc in range(4):
            acc = 0.0
            for m in range(4):
                acc += T_oh[b, r, m] * T_hl[li, m, cc]
            T[r, cc] = acc


@njit(cache=True, inline="always")
def point_bounds(x, y, z, alo, ahi, tv, o0, o1, o2, inv_h, eps):
    """``(box distance, TSDF lower bound, TSDF value)`` of a point (the object's box
    ``alo[0]..ahi[0]``, its TSDF ``tv`` with origin ``o``)."""
    a = aabb_distance(x, y, z, alo, ahi, 0)
    lb, s = tsdf_bound_at(x, y, z, tv, o0, o1, o2, inv_h, eps)
    return a, lb, s


@njit(cache=True, inline="always")
def coarse_bound(x, y, z, ob, og):
    """Lower bound of the signed distance at p from its box distance and the TSDF."""
    a = aabb_distance(x, y, z, og.aabb_lo, og.aabb_hi, 0)
    lb, _ = tsdf_lower_bound(x, y, z, ob)
    return max(a, lb)


@njit(cache=True, inline="always")
def _exact_or_bound(x, y, z, s, lb, a, band, og):
    """Exact signed distance of a point within the band; the band-clamped bound when its
    cell holds no candidates (it is then farther than the band from the surface)."""
    found, d, _, _, _, _ = exact_signed(x, y, z, og, 0)
    if found:
        return d
    if s > 0.0:
        return max(lb, band, a)
    return min(lb, -band)


# ======================================================================= clusters
# Reference counts in the loops over clusters: every read of a bundle's array field,
# and every array argument of an inlined helper whose uses span several basic blocks,
# costs an atomic increment and decrement per cluster that numba does not prune. So
# the cluster helpers take arrays and a tuple of floats (:func:`object_scalars`),
# never a bundle; the callers read the bundles once, before their loops; and the
# points' helper (:func:`bound_points`) is inlined only into the branch of the clusters
# within the band. Measured (issue 13, docs/results/restructure.md): the closing and
# link-distance kernels from x1.4 / x1.5 of 9f28931's time to x0.8.
@njit(cache=True, inline="always")
def object_scalars(ob):
    """``(o0, o1, o2, inv_h, eps, band)``: the object's TSDF origin, 1 / voxel size,
    interpolation bound and band (floats, free to pass into hot loops)."""
    origin = ob.origin
    return (origin[0], origin[1], origin[2], ob.inv_h, ob.eps, ob.band)


@njit(cache=True, inline="always")
def centre_bound(T, k, cl_center, cl_radius, alo, ahi, tv, sc):
    """Lower bound of cluster ``k`` at pose ``T``: its centre's bound minus its radius
    (arguments as :func:`bound_points`)."""
    x, y, z = xform(T, cl_center, k)
    a, lb, _ = point_bounds(x, y, z, alo, ahi, tv, sc[0], sc[1], sc[2], sc[3], sc[4])
    return max(a, lb) - cl_radius[k]


@njit(cache=True, inline="always")
def bound_points(T, k, pts, cl_start, alo, ahi, tv, sc, pscr):
    """``(bound, flag)`` of cluster ``k`` from its points: the minimum of their bounds;
    points that may be within the band get their TSDF value in ``pscr`` (the others
    ``inf``) and the cluster is :data:`CLUSTER_PENDING` if there is one."""
    o0, o1, o2, inv_h, eps, band = sc
    flag = CLUSTER_FINAL
    dk = np.inf
    for m in range(cl_start[k], cl_start[k + 1]):
        x, y, z = xform(T, pts, m)
        a, lb, s = point_bounds(x, y, z, alo, ahi, tv, o0, o1, o2, inv_h, eps)
        d = max(a, lb)
        if a > band or lb > band:
            pscr[m] = np.inf  # final: no exact distance needed
        else:
            pscr[m] = s  # pending: exact distance when refined
            flag = CLUSTER_PENDING
        if d < dk:
            dk = d
    return dk, flag


@njit(cache=True, inline="always")
def refine_cluster(T, k, pts, cl_start, alo, ahi, tv, sc, og, pscr):
    """The final value of a pending cluster: exact distances of its pending points
    (arguments as :func:`bound_points`; ``og`` the object's grid, read only for the
    pending points)."""
    o0, o1, o2, inv_h, eps, band = sc
    dk = np.inf
    for m in range(cl_start[k], cl_start[k + 1]):
        x, y, z = xform(T, pts, m)
        a, lb, s = point_bounds(x, y, z, alo, ahi, tv, o0, o1, o2, inv_h, eps)
        d = max(a, lb)
        if pscr[m] != np.inf:
            d = _exact_or_bound(x, y, z, s, lb, a, band, og)
        if d < dk:
            dk = d
    return dk


@njit(cache=True)
def features_near(T, li, ob, lg):
    """Smallest exact distance of an object feature to link ``li`` (at pose ``T``,
    3 x 4, object frame) within the band; inf when none is."""
    dg = np.inf
    feats = ob.features
    if feats.shape[0] == 0 or not lg.has[li]:
        return dg
    band = ob.band
    alo = lg.aabb_lo
    ahi = lg.aabb_hi
    for f in range(feats.shape[0]):
        # inverse of T: R^T, -R^T t
        f0 = feats[f, 0] - T[0, 3]
        f1 = feats[f, 1] - T[1, 3]
        f2 = feats[f, 2] - T[2, 3]
        x = T[0, 0] * f0 + T[1, 0] * f1 + T[2, 0] * f2
        y = T[0, 1] * f0 + T[1, 1] * f1 + T[2, 1] * f2
        z = T[0, 2] * f0 + T[1, 2] * f1 + T[2, 2] * f2
        if aabb_distance(x, y, z, alo, ahi, li) > band:
            continue
        found, d, _, _, _, _ = exact_signed(x, y, z, lg, li)
        if found and d < dg:
            dg = d
    return dg


# ===================================================================== link step
class StepWork(NamedTuple):
    """Per-thread arrays of :func:`link_step` (cluster axis ``K``, point axis ``P``)."""

    speed: np.ndarray  #: (K,) cluster speed bounds (m per unit closing time)
    value: np.ndarray  #: (K,) cluster values at their last evaluation
    pscr: np.ndarray  #: (P,) point TSDF values (inf: final)
    flag: np.ndarray  #: (K,) int8 CLUSTER_FINAL / CLUSTER_PENDING
    moved: np.ndarray  #: (K,) bound on each cluster's motion since its last evaluation


@njit(cache=True, inline="always")
def _bound_clusters(T, li, t_skip, half_thr, hs, ob, alo, ahi, w):
    """First pass of :func:`link_step`: every cluster of link ``li`` bounded (or kept at
    its decayed value); returns the smallest value and whether a cluster is pending."""
    value, moved, speed, flag, pscr = w.value, w.moved, w.speed, w.flag, w.pscr
    cl_center, cl_radius, pts, cl_start = hs.cl_center, hs.cl_radius, hs.pts, hs.cl_start
    tv = ob.values
    sc = object_scalars(ob)
    spacing = hs.spacing[li]
    far = ob.band + spacing
    dmin = np.inf
    pending = False
    for k in range(hs.link_cl[li], hs.link_cl[li + 1]):
        if t_skip > 0.0:
            # the cluster's last value minus how far it may have moved since is still a
            # lower bound; keep it while it is far and cannot limit this step (the step
            # may then grow at most by 1 / SKIP_FACTOR of the last one per iteration)
            lbk = value[k] - moved[k]
            v = speed[k]
            if lbk > far and (v <= 0.0 or lbk - spacing - half_thr >= t_skip * v):
                value[k] = lbk
                moved[k] = 0.0
                flag[k] = CLUSTER_FINAL
                if lbk < dmin:
                    dmin = lbk
                continue
            moved[k] = 0.0
        # centre, then points: the points' helper is inlined only into the branch that
        # needs it, which keeps its arrays' reference counts off the far clusters' path
        dk = centre_bound(T, k, cl_center, cl_radius, alo, ahi, tv, sc)
        flag[k] = CLUSTER_FINAL
        if not dk > sc[5]:  # not "<=": a NaN bound takes the points path
            dk, flag[k] = bound_points(T, k, pts, cl_start, alo, ahi, tv, sc, pscr)
        value[k] = dk
        if flag[k] == CLUSTER_PENDING:
            pending = True
        if dk < dmin:
            dmin = dk
    return dmin, pending


@njit(cache=True, inline="always")
def _next_pending(k0, k1, sub, half_thr, value, speed, flag):
    """The pending cluster to refine next and its key: one that may touch (key -inf),
    else the one allowing the smallest step; ``kb = -1`` when none is pending."""
    kb = -1
    best = np.inf
    for k in range(k0, k1):
        if flag[k] != CLUSTER_PENDING:
            continue
        if value[k] <= 2.0 * half_thr:
            key = -np.inf  # may touch: always refined
        elif speed[k] > 0.0:
            key = (value[k] - sub - half_thr) / speed[k]
        else:
            key = np.inf
        if key < best or kb < 0:
            best = key
            kb = k
    return kb, best


@njit(cache=True)
def _refine_for_step(T, li, sub, half_thr, hs, ob, og, w):
    """Second pass of :func:`link_step`: refine pending clusters in increasing order of
    the step they allow, every one that may touch and then while one allows a smaller
    step than the final clusters do."""
    value, speed, flag, pscr = w.value, w.speed, w.flag, w.pscr
    pts, cl_start, alo, ahi, tv = hs.pts, hs.cl_start, og.aabb_lo, og.aabb_hi, ob.values
    sc = object_scalars(ob)
    k0 = hs.link_cl[li]
    k1 = hs.link_cl[li + 1]
    tau_ref = np.inf  # smallest step allowed by the clusters already final
    for k in range(k0, k1):
        if flag[k] == CLUSTER_FINAL and speed[k] > 0.0:
            tau_ref = min(tau_ref, (value[k] - sub - half_thr) / speed[k])
    while True:
        kb, best = _next_pending(k0, k1, sub, half_thr, value, speed, flag)
        if kb < 0 or (best > -np.inf and best >= tau_ref):
            break
        value[kb] = refine_cluster(T, kb, pts, cl_start, alo, ahi, tv, sc, og, pscr)
        flag[kb] = CLUSTER_FINAL
        if speed[kb] > 0.0:
            tau_ref = min(tau_ref, (value[kb] - sub - half_thr) / speed[kb])


# inlined into advance._evaluate_links: a call per link and iteration increments the
# reference counts of its arrays, shared by the threads (measured, 2 threads, 2,000
# closings: advancement kernel 2.25-2.72 -> 1.46-1.49 CPU s; docs/results/restructure.md)
@njit(cache=True, inline="always")
def link_step(T, li, vlink, t_skip, half_thr, hs, ob, og, lg, w):
    """One link at pose ``T`` (3 x 4, object frame): ``(distance lower bound, safe step)``.

    ``vlink`` is the link's largest cluster speed bound. ``t_skip > 0`` (closing):
    ``w.value`` holds each cluster's value at its last evaluation and ``w.moved`` a
    bound on its motion since (metres); a far cluster whose bound allows a step
    ``>= t_skip`` keeps its decayed value unevaluated. The step and the contact decision
    are those of computing every exact distance (module docstring).
    """
    k0 = hs.link_cl[li]
    k1 = hs.link_cl[li + 1]
    band = ob.band
    dmin, pending = _bound_clusters(T, li, t_skip, half_thr, hs, ob, og.aabb_lo, og.aabb_hi, w)
    # the guard and the spacing term are decided on the bounds; where they say "guard"
    # and the exact values would not, the features are checked and the spacing is not
    # subtracted, which is as safe
    guard = dmin < band + hs.spacing[li]
    sub = 0.0 if guard else hs.spacing[li]
    if pending:  # (a call passes every array of its bundles: skip it when idle)
        _refine_for_step(T, li, sub, half_thr, hs, ob, og, w)
    value = w.value
    speed = w.speed
    dmin = np.inf
    tau = np.inf
    for k in range(k0, k1):
        dmin = min(dmin, value[k])
        if speed[k] > 0.0:
            tau = min(tau, (value[k] - sub - half_thr) / speed[k])
    dg = np.inf  # nearest object feature found within the band
    if guard:
        dg = features_near(T, li, ob, lg)
        if vlink > 0.0:
            # features not found are beyond the band: bound them by the band
            tau = min(tau, (min(dg, band) - half_thr) / vlink)
    return min(dmin, dg), tau


# ================================================================= link distance
class SearchWork(NamedTuple):
    """Per-thread arrays of :func:`link_distance`."""

    gval: np.ndarray  #: (G,) group bounds (inf once opened)
    cval: np.ndarray  #: (K,) cluster values
    cflag: np.ndarray  #: (K,) int8
    pscr: np.ndarray  #: (P,)


@njit(cache=True, inline="always")
def _smallest_open_cluster(g0, g1, gr_start, gval, cval):
    kb = -1
    kv = np.inf
    for g in range(g0, g1):
        if gval[g] != np.inf:
            continue  # unopened (opened groups are marked inf)
        for k in range(gr_start[g], gr_start[g + 1]):
            if cval[k] < kv:
                kv = cval[k]
                kb = k
    return kb, kv


@njit(cache=True)
def link_distance(T, li, hs, ob, og, lg, w):
    """Distance of link ``li`` at pose ``T`` (3 x 4, object frame), by best-first search.

    The same value as evaluating every sample (exact when within the band, the samples'
    lower bound beyond; the object features checked when within band + spacing), but
    groups of clusters and clusters are opened in increasing order of their bounds and
    exact distances computed only until the smallest remaining bound is exact.
    """
    gval = w.gval
    cval = w.cval
    cflag = w.cflag
    pscr = w.pscr
    gr_start, gr_center, gr_radius = hs.gr_start, hs.gr_center, hs.gr_radius
    cl_center, cl_radius, pts, cl_start = hs.cl_center, hs.cl_radius, hs.pts, hs.cl_start
    alo, ahi, tv = og.aabb_lo, og.aabb_hi, ob.values
    sc = object_scalars(ob)
    g0 = hs.link_gr[li]
    g1 = hs.link_gr[li + 1]
    for g in range(g0, g1):
        x, y, z = xform(T, gr_center, g)
        a, lb, _ = point_bounds(x, y, z, alo, ahi, tv, sc[0], sc[1], sc[2], sc[3], sc[4])
        gval[g] = max(a, lb) - gr_radius[g]
    dmin = np.inf
    while True:
        gb = -1  # smallest unopened group
        gv = np.inf
        for g in range(g0, g1):
            if gval[g] < gv:
                gv = gval[g]
                gb = g
        kb, kv = _smallest_open_cluster(g0, g1, gr_start, gval, cval)
        if gb >= 0 and (kb < 0 or gv < kv):
            gval[gb] = np.inf  # open group gb: bound its clusters
            for k in range(gr_start[gb], gr_start[gb + 1]):
                dk = centre_bound(T, k, cl_center, cl_radius, alo, ahi, tv, sc)
                cflag[k] = CLUSTER_FINAL
                if not dk > sc[5]:  # not "<=": a NaN bound takes the points path
                    dk, cflag[k] = bound_points(T, k, pts, cl_start, alo, ahi, tv, sc, pscr)
                cval[k] = dk
            continue
        if kb < 0:
            break  # the link has no samples
        if cflag[kb] == CLUSTER_PENDING:
            cval[kb] = refine_cluster(T, kb, pts, cl_start, alo, ahi, tv, sc, og, pscr)
            cflag[kb] = CLUSTER_FINAL
            continue
        dmin = kv  # the smallest bound is final: the link's distance
        break
    dg = np.inf
    if dmin < ob.band + hs.spacing[li]:
        dg = features_near(T, li, ob, lg)
    return min(dmin, dg)


@njit(cache=True, parallel=True)
def distance_kernel(T_oh, T_hl, link_on, hs, ob, og, lg, out_d):
    """Per (grasp, link): :func:`link_distance` (inf where ``link_on`` is False).

    ``T_oh`` (B, 4, 4) hand poses, ``T_hl`` (B, L, 4, 4) link poses, ``link_on`` (B, L)
    bool, ``out_d`` (B, L) output.
    """
    B = T_oh.shape[0]
    L = link_on.shape[1]
    K = hs.cl_radius.shape[0]
    for b in prange(B):
        T = np.empty((3, 4))
        w = SearchWork(
            np.empty(max(hs.gr_radius.shape[0], 1)),
            np.empty(max(K, 1)),
            np.zeros(max(K, 1), np.int8),
            np.empty(max(hs.pts.shape[0], 1)),
        )
        for li in range(L):
            out_d[b, li] = np.inf
            if not link_on[b, li]:
                continue
            pose_3x4(T_oh, b, T_hl[b], li, T)
            out_d[b, li] = link_distance(T, li, hs, ob, og, lg, w)
