"""Ferrari-Canny epsilon metric with GraspIt! semantics (Dex-Net's selectable).

Model
-----
Contact ``i`` at point ``p_i`` (object frame, metres) with unit normal ``n_i``
pointing **into** the object has a linearised friction cone of ``K = n_edges``
edges::

    f_ik = n_i + mu * (cos(2 pi k / K) t1_i + sin(2 pi k / K) t2_i),   k = 0..K-1

i.e. every edge has a **unit normal component** (its length is ``sqrt(1 + mu^2)``).
This is what GraspIt! does (``Contact::wrenchFromFrictionEdge``: ``normal +
tangentX*cof*edge[0] + tangentY*cof*edge[1]`` with the normal force "normalised
here to 1N") and what Dex-Net does (``Contact3D.friction_cone``: ``in_normal +
friction_coef * tan_vec``); neither rescales the edge to unit length. Each edge
gives the wrench ::

    w_ik = [f_ik,  (p_i - center) x f_ik * torque_scale]          (6,)

With ``mu = 0`` the ``K`` edges coincide and one wrench per contact is kept.

Grasp wrench space (GWS) and epsilon
------------------------------------
``norm="L1"`` (default; GraspIt's "L1 Norm" GWS, Ferrari-Canny's Q1): the convex
hull of the union of all contact wrenches (sum of normal forces <= 1).
``norm="Linf"`` (GraspIt's "LInfinity Norm"): the convex hull of the Minkowski sum
of the per-contact sets ``{0} u {w_i1..w_iK}`` (each normal force <= 1); like
GraspIt, the zero wrench is included per contact (``minkowskiSum`` recurses with
"a sum that doesn't include any contribution from this contact").

``epsilon`` = the distance from the origin to the nearest hull facet when the
origin is strictly inside the hull (force closure), i.e. the radius of the largest
origin-centred ball inside the GWS.

**Ordering.** The L1 GWS is contained in the L-infinity GWS (every union point is
a Minkowski-sum point with the other contacts at 0), so
``epsilon(norm="Linf") >= epsilon(norm="L1")`` (failures included: L1 force closure
implies L-infinity force closure).
**Monotonicity.** The zero-friction wrench of a contact is the mean of its cone
edges, so cones at ``mu1 < mu2`` are nested and epsilon is non-decreasing in ``mu``.
**Invariance.** A rigid motion applied to points, normals, center *and* the friction
tangents maps every wrench by the orthogonal ``diag(R, R)``, so epsilon is unchanged.
With the default GraspIt tangent rule (below) the tangents follow the scene exactly
for translations and rotations about the x axis; for other rotations the discrete
cone turns about its normal and epsilon changes slightly (pass ``tangents`` to avoid).

Friction-cone edge orientation
------------------------------
The ``K`` edges of a contact's cone sit at angles ``2 pi k / K`` from the first
tangent ``t1`` in the tangent plane, turning towards ``t2 = n x t1``; edge ``k = 0``
is ``n + mu t1``. ``t1`` comes from the convention's rule (below) or from the
``tangents`` argument. A K-edge cone is a polygon inscribed in the circular friction
cone, so its orientation matters by at most the gap between the inscribed and the
circumscribed polygon (friction ``mu cos(pi / K)`` to ``mu``); cones of ``K = 8, 16,
32, 64`` edges are nested and epsilon converges from below as ``K`` grows (on the PR2
pinch: 0.0758, 0.0804, 0.0808, 0.0810). Pass ``tangents`` that move with the scene
for exact invariance under rigid motions.

Conventions
-----------
``convention="graspit"`` (default)
    * tangents: ``t1 = normalise(n x [1,0,0])`` (``n x [0,0,1]`` when ``n`` is
      parallel to x), ``t2 = n x t1`` (GraspIt's ``Contact`` constructor);
    * torque scale: ``torque_scale = 1 / maxRadius``, the largest distance of an
      object vertex from the centre of mass (:func:`graspit_torque_scale`);
    * failure: GraspIt's ``QualEpsilon`` returns ``-1`` -> pass ``failure_value=-1``;
    * soft fingers (``soft=True``): GraspIt's ``SoftContact`` friction ellipsoid --
      tangential friction up to ``mu`` and torsional moment about the normal up to
      ``torsional_mu`` (metres, per unit normal force), sampled at latitudes
      ``phi = 0, +-pi/4, +-pi/2`` with ``K, m, m, 1, 1`` edges, ``m = max(3,
      round(5K/8))`` (GraspIt's 8, 5, 5, 1, 1 for ``K = 8``); an edge at ``(theta, phi)``
      has friction ``mu cos(phi) (cos theta t1 + sin theta t2)`` and torsion
      ``torsional_mu sin(phi) n`` added to its torque before scaling. Points are placed
      on the ellipsoid parametrically (GraspIt projects them radially in millimetre
      units, which is unit-dependent). Default ``torsional_mu = mu * 8 r / 15`` with
      ``r = 5 mm``: GraspIt's mattress-model value ``8 sqrt(ab) / 15`` for a circular
      patch of radius ``r``.
``convention="dexnet"``
    * tangents: Dex-Net's ``Contact3D.tangents`` (the last two left singular vectors
      of the normal as a 3x1 matrix);
    * torque scale: Dex-Net uses ``1 / median(bounding-box max corner)`` of the mesh for
      ``ferrari_canny_L1`` (:func:`dexnet_torque_scale`), moment arm from the mesh
      centre of mass;
    * failure: 0 (Dex-Net returns 0.0);
    * soft fingers: Dex-Net's ``grasp_matrix`` adds two *pure torsion* wrenches
      ``[0, +-torsional_mu n torque_scale]`` per contact; default ``torsional_mu =
      pi r^2 mu`` with Dex-Net's ``finger_radius`` ``r = 5 mm``.
    * differences that remain: Dex-Net tests "zero in hull" with a QP and tolerances
      (``wrench_norm_thresh = 1e-3``, a coefficient count ``> 1e-4``) and measures each
      facet by a QP min-norm point; we use the exact hull test (same value when the
      origin is well inside). Dex-Net's default ``friction_coef`` is 0.5; pass ``mu``.

Failure reasons (``EpsilonResult.reason``)
------------------------------------------
``'ok'``                  force closure, ``value`` = epsilon > 0.
``'too_few_contacts'``    no contact, or fewer than 7 distinct wrenches (a 6-D hull
                          with the origin inside needs at least 7 points).
``'degenerate_hull'``     the wrenches span fewer than 6 dimensions (e.g. two hard
                          contacts: no torque about the line through them).
``'origin_outside_hull'`` the origin is outside or on the boundary of the GWS
                          (distance <= ``FC_TOL`` times the largest wrench norm).
``'qhull_error'``         every qhull option set of :data:`~nearcontact.grasp.hull.HULL_ATTEMPTS` failed on a
                          full-rank wrench set (not seen on any grasp of the test and
                          benchmark sets since the retries exist); ``message`` carries
                          each attempt's text.
On failure ``value = failure_value`` (0 by default, GraspIt's -1 selectable).

Algorithm and speed (exact)
---------------------------
A plain implementation takes ``min(-offset)`` over ``scipy.spatial.ConvexHull(W)``
(qhull with exact pre-merging ``Qx``). We return the same number faster:

1. **Rank test** (SVD of ``W``) -> ``'degenerate_hull'`` without qhull.
2. **Separation test**: a few Gilbert (min-norm point) steps; a point ``x`` of the
   hull with ``x . w > 0`` for all ``w`` certifies the origin is outside.
3. **Active set with a certificate**: for ``S`` a subset of ``W``,
   ``conv(S) c conv(W)`` so ``eps(S) <= eps(W)``; if the nearest facet of ``conv(S)``
   also has every point of ``W`` below it, it supports ``conv(W)`` and
   ``eps(W) <= eps(S)``, hence equality. Starting from the 12 points extreme along
   ``+-e_j`` (plus support points along 48 fixed directions if those are flat), we add the most violating point of each of the 10 nearest facets of
   ``conv(S)`` and repeat, with incremental qhull without merging (``Q0``: merging is
   what makes plain qhull slow; the certificate check guards the result). Typically
   ``S`` ends with a third of the 96 wrenches of 12 contacts. Any qhull precision
   error, a facet violated by a point of ``S`` itself, or no progress falls back to
   the plain full hull (``Qx``), so the value is always the plain one to rounding.
4. **Precision failures are retried**, never reported as degenerate: parallel-jaw
   pinches give highly symmetric wrench sets (two pads of coplanar contacts with
   opposite normals) on which qhull's default ``Qx`` stops with ``QH6271``
   (dupridge). :func:`~nearcontact.grasp.hull.full_hull` then retries with wide merges allowed (``Q12``) and
   with joggled input (``QJ``), polishing every facet offset to the exact support of
   the unperturbed wrenches and rejecting attempts whose offsets disagree with it
   (:data:`~nearcontact.grasp.hull.HULL_ATTEMPTS`). Only a rank-deficient set is ``'degenerate_hull'``. On
   the paper's PR2 pinch of box-m the retry gives 0.07584 (a joggled hull and a
   linear program along the facet normal agree to 1e-7); about 1 % of noisy PR2 and
   Barrett grasps needed it (18 of 1,450 in a sample of box, cube and cylinder
   grasps: 16 became force closure, 2 origin-outside).
Measured in ``benchmarks/grasp.py`` (3 / 6 / 12 contacts, same run as the plain
implementation). ``with_volume=True`` needs the full hull and takes the plain path.

The L-infinity GWS is the hull of up to ``prod_i (K_i + 1)`` Minkowski-sum points
(pruned to hull vertices contact by contact); these sums are highly degenerate
(parallel faces), so qhull needs merging and is slow: 3 contacts x 8 edges take about
a second, and sums above :data:`MAX_MINKOWSKI_POINTS` are refused with a
:class:`~nearcontact.errors.GraspError` before any work (GraspIt! has the same blow-up).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, fields

import numpy as np

from ..errors import GraspError
from .contacts import Contacts, GraspInputError, as_points, normalise_normals
from .hull import (
    HULL_ATTEMPTS,
    HULL_CHECK_TOL,
    MAX_MINKOWSKI_POINTS,
    RANK_TOL,
    QhullFailed,
    active_set,
    full_hull,
    minkowski_points,
    separated,
)
from .materials import DEFAULT_MU
from .wrench_sets import contact_wrench_sets as _contact_wrench_sets
from .wrench_sets import default_torsional_mu as _default_torsional_mu
from .wrench_sets import mixed_wrench_sets as _mixed_wrench_sets
from .wrench_sets import per_contact as _per_contact
from .wrench_sets import tangents_graspit as _tangents_graspit  # noqa: F401 (tests)

__all__ = [
    "EpsilonResult",
    "EpsilonSettings",
    "HULL_ATTEMPTS",  # the hull constants (grasp.hull) stay importable from here
    "HULL_CHECK_TOL",
    "MAX_MINKOWSKI_POINTS",
    "REASONS",
    "dexnet_torque_scale",
    "epsilon",
    "epsilon_batch",
    "graspit_torque_scale",
    "grasp_wrenches",
    "wrench_space_epsilon",
]

#: Reason codes of :class:`EpsilonResult` and their meaning.
REASONS: dict[str, str] = {
    "ok": "force closure: the origin is strictly inside the grasp wrench space",
    "too_few_contacts": "too few contacts / distinct wrenches for a 6-D wrench space",
    "degenerate_hull": "the contact wrenches span fewer than 6 dimensions",
    "origin_outside_hull": "the origin is outside or on the boundary of the grasp wrench space",
    "qhull_error": "qhull failed to build the grasp wrench space",
}

#: The origin counts as inside only if it is farther than FC_TOL * max|w| from every facet.
FC_TOL: float = 1e-12
#: Relative tolerance of the active-set certificate (facet violation, times max|w|).
CERT_TOL: float = 1e-13

_log = logging.getLogger(__name__)

_NORMS = {"l1": "L1", "linf": "Linf", "l-inf": "Linf", "l_inf": "Linf", "inf": "Linf"}
_NORMS["linfinity"] = "Linf"
_CONVENTIONS = ("graspit", "dexnet")


@dataclass(frozen=True, eq=False)
class EpsilonResult:
    """Result of :func:`epsilon`.

    Attributes
    ----------
    value : float
        Epsilon (> 0) on force closure, else ``failure_value`` (0 by default).
    reason : str
        One of :data:`REASONS` (``'ok'`` on success).
    message : str
        Human-readable explanation (numbers included).
    force_closure : bool
        True iff ``reason == 'ok'``.
    n_contacts : int
        Number of contacts given.
    n_wrenches : int
        Number of wrenches the GWS was built from (union points for L1, duplicates
        removed when ``mu = 0`` and in :func:`wrench_space_epsilon`; Minkowski-sum
        points after pruning for L-infinity).
    distance : float
        Signed distance of the nearest facet (== ``value`` on force closure; <= 0
        when the origin is outside; NaN when no hull was needed to decide).
    facet_normal : (6,) float64 or None
        Unit outward normal of the nearest GWS facet (GraspIt's "min wrench"
        direction), or None.
    volume : float
        GWS hull volume (GraspIt's other metric), only with ``with_volume=True``;
        NaN otherwise or when there is no full-dimensional hull.
    norm, convention : str
        The settings used.
    """

    value: float
    reason: str
    message: str
    force_closure: bool
    n_contacts: int
    n_wrenches: int
    distance: float = math.nan
    facet_normal: np.ndarray | None = field(default=None, repr=False)
    volume: float = math.nan
    norm: str = "L1"
    convention: str = "graspit"

    def __float__(self) -> float:
        return float(self.value)


@dataclass(frozen=True)
class EpsilonSettings:
    """The wrench-space settings of :func:`epsilon` that a caller scoring many grasps of
    one object fixes once (:func:`~nearcontact.grasp.noise.expected_epsilon`).

    Checked on construction (a :class:`~nearcontact.errors.GraspError` before any
    closing or hull work). The torque scale and centre are per object and stay apart.

    Attributes
    ----------
    mu : float >= 0
        Friction coefficient (default :data:`~nearcontact.grasp.materials.DEFAULT_MU`,
        0.4).
    n_edges : int >= 3
        Friction cone edges (8).
    norm : 'L1' or 'Linf'
    convention : 'graspit' or 'dexnet'
    failure_value : float
        ``value`` without force closure (0; GraspIt: -1).
    contact : 'hard', 'soft' or 'auto'
        Contact model (:mod:`nearcontact.grasp.contact_model`; default ``'hard'``).
    """

    mu: float = DEFAULT_MU
    n_edges: int = 8
    norm: str = "L1"
    convention: str = "graspit"
    failure_value: float = 0.0
    contact: str = "hard"

    def __post_init__(self):
        from .contact_model import check_contact_model

        check_contact_model(self.contact)
        _check_scalar("mu", self.mu, minimum=0.0)
        _check_n_edges(self.n_edges)
        _check_norm(self.norm)
        _check_convention(self.convention)
        _check_scalar("failure_value", self.failure_value)

    def as_kwargs(self) -> dict:
        """``{name: value}`` of every field but ``contact``: keywords of :func:`epsilon` /
        :func:`epsilon_batch` (which takes ``contact`` and the hand besides)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "contact"}


# ---------------------------------------------------------------------------
# torque scales
# ---------------------------------------------------------------------------
def _vertices_of(mesh_or_vertices) -> np.ndarray:
    obj = mesh_or_vertices
    if hasattr(obj, "mesh") and not hasattr(obj, "vertices"):  # PreparedObject
        obj = obj.mesh
    verts = getattr(obj, "vertices", obj)
    v = as_points(verts, "vertices")
    if v.ndim != 2 or len(v) == 0:
        raise GraspInputError(f"vertices must have shape (m, 3) with m >= 1, got {v.shape}")
    return v


def graspit_torque_scale(mesh_or_vertices, center) -> float:
    """GraspIt's torque scale ``1 / maxRadius``.

    ``maxRadius`` is the largest distance of an object vertex from ``center`` (the
    centre of mass), GraspIt's ``GraspableBody::computeDefaultMaxRadius``.

    Parameters
    ----------
    mesh_or_vertices : trimesh.Trimesh, PreparedObject or (m, 3) float, metres
    center : (3,) float, metres, object frame

    Returns
    -------
    float, 1 / metres
    """
    v = _vertices_of(mesh_or_vertices)
    c = as_points(center, "center").reshape(-1)
    if c.shape != (3,):
        raise GraspInputError(f"center must have shape (3,), got {c.shape}")
    r = float(np.sqrt(((v - c) ** 2).sum(axis=1).max()))
    if not r > 0:
        raise GraspError("all vertices coincide with center: maxRadius is 0")
    return 1.0 / r


def dexnet_torque_scale(mesh_or_vertices) -> float:
    """Dex-Net's ``ferrari_canny_L1`` torque scale ``1 / median(max corner of the bbox)``.

    Dex-Net computes ``mn, mx = obj.mesh.bounding_box(); 1.0 / np.median(mx)`` in
    the mesh frame (which Dex-Net centres on the mesh); the result depends on where
    the mesh origin is.
    """
    v = _vertices_of(mesh_or_vertices)
    m = float(np.median(v.max(axis=0)))
    if not m > 0:
        raise GraspError(
            f"median of the bounding-box max corner is {m:.3g} <= 0; Dex-Net's torque "
            "scale needs a mesh around its origin"
        )
    return 1.0 / m


def _decide(W, *, n_contacts, failure_value, with_volume, norm, convention, min_points=7):
    """Epsilon of the hull of the rows of W (already deduplicated)."""
    N = len(W)
    common = dict(n_contacts=n_contacts, n_wrenches=N, norm=norm, convention=convention)

    def fail(reason, message, **kw):
        return EpsilonResult(
            value=float(failure_value),
            reason=reason,
            message=message,
            force_closure=False,
            **common,
            **kw,
        )

    if N < min_points:
        return fail(
            "too_few_contacts",
            f"{n_contacts} contact(s) give {N} distinct wrench(es); a 6-D grasp wrench space "
            "with the origin inside needs at least 7",
        )
    scale = float(np.sqrt(np.einsum("ij,ij->i", W, W).max()))
    s = np.linalg.svd(W, compute_uv=False)
    rank = int(np.sum(s > RANK_TOL * s[0]))
    if rank < 6:
        return fail(
            "degenerate_hull",
            f"the {N} wrenches span only {rank} of 6 dimensions (singular values "
            f"{np.array2string(s, precision=2)}); no force closure is possible",
        )
    if not with_volume and separated(W, FC_TOL * scale * scale):
        return fail(
            "origin_outside_hull",
            "a separating hyperplane through the origin exists: every wrench has a positive "
            "component along one direction, so the origin is outside the grasp wrench space",
        )
    volume = math.nan
    try:
        if with_volume:
            raise QhullFailed("volume requested: full hull")
        dist, normal, _ = active_set(W, CERT_TOL * scale)
    except QhullFailed as why:
        if not with_volume:
            _log.debug("epsilon: active set fell back to the full hull on %d wrenches: %s", N, why)
        try:
            eq, volume = full_hull(W, with_volume)
        except QhullFailed as exc:
            return fail("qhull_error", f"qhull failed on {N} wrenches: {exc}")
        j = int(np.argmax(eq[:, 6]))  # min(-offset)
        dist, normal = float(-eq[j, 6]), eq[j, :6].copy()
    if dist <= FC_TOL * scale:
        where = "on the boundary of" if dist > -FC_TOL * scale else "outside"
        return fail(
            "origin_outside_hull",
            f"the origin is {where} the grasp wrench space (nearest facet at signed distance "
            f"{dist:.3e}); no force closure",
            distance=dist,
            facet_normal=normal,
            volume=volume,
        )
    return EpsilonResult(
        value=dist,
        reason="ok",
        message=f"force closure, epsilon = {dist:.6g}",
        force_closure=True,
        distance=dist,
        facet_normal=normal,
        volume=volume,
        **common,
    )


# ---------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------
def _check_scalar(name, value, *, minimum=None, strict=False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise GraspError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(v):
        raise GraspError(f"{name} must be finite, got {v}")
    if minimum is not None and (v <= minimum if strict else v < minimum):
        raise GraspError(f"{name} must be {'>' if strict else '>='} {minimum}, got {v}")
    return v


def _check_n_edges(n_edges) -> int:
    if isinstance(n_edges, bool) or int(n_edges) != n_edges or int(n_edges) < 3:
        raise GraspError(f"n_edges must be an integer >= 3, got {n_edges!r}")
    return int(n_edges)


def _check_norm(norm) -> str:
    key = str(norm).lower()
    if key not in _NORMS:
        raise GraspError(f"norm must be 'L1' or 'Linf', got {norm!r}")
    return _NORMS[key]


def _check_convention(convention) -> str:
    conv = str(convention).lower()
    if conv not in _CONVENTIONS:
        raise GraspError(f"convention must be one of {_CONVENTIONS}, got {convention!r}")
    return conv


def _prepare(
    points,
    normals,
    center,
    torque_scale,
    mu,
    n_edges,
    norm,
    convention,
    soft,
    torsional_mu,
    failure_value,
    tangents,
):
    p = as_points(points, "points")
    if p.ndim != 2:
        raise GraspInputError(f"points must have shape (n, 3), got {p.shape}")
    n_contacts = len(p)
    nrm = np.asarray(normals, dtype=np.float64)
    if nrm.shape != p.shape:
        raise GraspInputError(f"normals must have shape {p.shape} like points, got {nrm.shape}")
    n = normalise_normals(nrm) if n_contacts else nrm.reshape(0, 3)
    c = as_points(center, "center").reshape(-1)
    if c.shape != (3,):
        raise GraspInputError(f"center must have shape (3,), got {np.shape(center)}")
    ts = _check_scalar("torque_scale", torque_scale, minimum=0.0, strict=True)
    mu = _check_scalar("mu", mu, minimum=0.0)
    n_edges = _check_n_edges(n_edges)
    norm = _check_norm(norm)
    convention = _check_convention(convention)
    failure_value = _check_scalar("failure_value", failure_value)
    if torsional_mu is None:
        torsional_mu = _default_torsional_mu(mu, convention)
    torsional_mu = _check_scalar("torsional_mu", torsional_mu, minimum=0.0)
    return (
        p,
        n,
        c,
        ts,
        mu,
        n_edges,
        norm,
        convention,
        bool(soft),
        torsional_mu,
        failure_value,
        n_contacts,
    )


def grasp_wrenches(
    points,
    normals,
    *,
    center,
    torque_scale,
    mu: float = DEFAULT_MU,
    n_edges: int = 8,
    convention: str = "graspit",
    soft: bool = False,
    torsional_mu: float | None = None,
    tangents=None,
) -> np.ndarray:
    """Contact wrenches ``(n, m, 6)``: ``m`` wrenches (``[force, scaled torque]``) per contact.

    Same model and arguments as :func:`epsilon` (``m = n_edges``, 1 when ``mu == 0``,
    plus the soft-finger edges when ``soft``).
    """
    prep = _prepare(
        points,
        normals,
        center,
        torque_scale,
        mu,
        n_edges,
        "L1",
        convention,
        soft,
        torsional_mu,
        0.0,
        tangents,
    )
    p, n, c, ts, mu, n_edges, _, convention, soft, tmu, _, n_contacts = prep
    if n_contacts == 0:
        return np.zeros((0, 1 if mu == 0 else n_edges, 6))
    return _contact_wrench_sets(p, n, c, ts, mu, n_edges, convention, soft, tmu, tangents)


def wrench_space_epsilon(
    wrenches,
    *,
    norm: str = "L1",
    failure_value: float = 0.0,
    with_volume: bool = False,
    convention: str = "graspit",
) -> EpsilonResult:
    """Epsilon of a grasp wrench space given its wrenches directly.

    Parameters
    ----------
    wrenches : (N, 6) float, or (n_contacts, m, 6) float, or list of (m_i, 6)
        Contact wrenches ``[force, scaled torque]``. A 2-D array is one set (one
        "contact" per row for ``'Linf'``); a 3-D array or list groups them by contact.
    norm : 'L1' or 'Linf'
        Hull of the union, or hull of the Minkowski sum of ``{0} u set_i``.
    failure_value, with_volume
        As in :func:`epsilon`.
    """
    norm = _check_norm(norm)
    convention = _check_convention(convention)
    failure_value = _check_scalar("failure_value", failure_value)
    if isinstance(wrenches, (list, tuple)):
        sets = [np.asarray(s, dtype=np.float64).reshape(-1, 6) for s in wrenches]
    else:
        arr = np.asarray(wrenches, dtype=np.float64)
        if arr.ndim == 2 and arr.shape[1] == 6:
            sets = [arr] if norm == "L1" else [row[None] for row in arr]
        elif arr.ndim == 3 and arr.shape[2] == 6:
            sets = list(arr)
        else:
            raise GraspInputError(f"wrenches must have shape (N, 6) or (n, m, 6), got {arr.shape}")
    for i, s in enumerate(sets):
        if not np.all(np.isfinite(s)):
            raise GraspInputError(f"wrenches of contact {i} contain non-finite entries")
    return _gws_epsilon(sets, len(sets), norm, convention, failure_value, with_volume)


def _gws_epsilon(sets, n_contacts, norm, convention, failure_value, with_volume, dedupe=True):
    common = dict(norm=norm, convention=convention)
    if n_contacts == 0 or sum(len(s) for s in sets) == 0:
        return EpsilonResult(
            value=float(failure_value),
            reason="too_few_contacts",
            message="no contacts: there is no grasp wrench space",
            force_closure=False,
            n_contacts=n_contacts,
            n_wrenches=0,
            **common,
        )
    if norm == "L1":
        W = np.concatenate(sets)
        if dedupe:
            W = np.unique(W, axis=0)
    else:
        W = minkowski_points([np.unique(s, axis=0) for s in sets])
    return _decide(
        np.ascontiguousarray(W),
        n_contacts=n_contacts,
        failure_value=failure_value,
        with_volume=with_volume,
        norm=norm,
        convention=convention,
    )


def epsilon(
    points,
    normals,
    *,
    center,
    torque_scale,
    mu: float = DEFAULT_MU,
    n_edges: int = 8,
    norm: str = "L1",
    convention: str = "graspit",
    soft: bool = False,
    torsional_mu: float | None = None,
    failure_value: float = 0.0,
    tangents=None,
    with_volume: bool = False,
) -> EpsilonResult:
    """Ferrari-Canny epsilon of a grasp (model, conventions and reasons: module docstring).

    Parameters
    ----------
    points : (n, 3) float, metres, object frame
        Contact points on the object surface.
    normals : (n, 3) float, object frame
        Contact normals pointing **into** the object; normalised here (a zero normal
        raises :class:`~nearcontact.grasp.contacts.GraspInputError`).
    center : (3,) float, metres, object frame
        Torque reference point, the object's centre of mass.
    torque_scale : float > 0, 1 / metres
        Torque multiplier; GraspIt: ``1 / maxRadius`` (:func:`graspit_torque_scale`),
        Dex-Net: :func:`dexnet_torque_scale`.
    mu : float >= 0, or (n,) float
        Friction coefficient (default 0.4, GraspIt's wood-on-wood; see
        :mod:`nearcontact.grasp.materials`); an array gives each contact its own
        (GraspIt: the static coefficient of the two bodies' materials).
    n_edges : int >= 3
        Friction cone edges ``K`` (GraspIt: 8).
    norm : 'L1' (default) or 'Linf'
        GWS type: hull of the union, or of the Minkowski sum of the contact sets.
    convention : 'graspit' (default) or 'dexnet'
        Tangent rule and soft-finger model (module docstring).
    soft : bool, or (n,) bool
        Soft-finger contacts (torsional friction about the normal); an array marks each
        contact (GraspIt: ``SoftContact`` where a body is elastic, a point contact
        elsewhere).
    torsional_mu : float >= 0, or (n,) float, optional
        Soft-finger torsion coefficient (metres); default (None, or NaN entries) per
        convention from each contact's ``mu``.
    failure_value : float
        ``value`` without force closure (0; GraspIt: -1).
    tangents : (n, 3) float, optional
        First friction tangent per contact (projected onto the tangent plane),
        overriding the convention's rule; use it for exact rotation invariance.
    with_volume : bool
        Also compute the GWS volume (builds the full hull: slower).

    Returns
    -------
    EpsilonResult
    """
    mixed = not (np.ndim(mu) == 0 and np.ndim(soft) == 0 and np.ndim(torsional_mu) == 0)
    prep = _prepare(
        points,
        normals,
        center,
        torque_scale,
        float(np.max(mu, initial=0.0)) if mixed else mu,
        n_edges,
        norm,
        convention,
        False if mixed else soft,
        0.0 if mixed else torsional_mu,
        failure_value,
        tangents,
    )
    p, n, c, ts, mu_s, n_edges, norm, convention, soft_s, tmu, failure_value, n_contacts = prep
    if n_contacts == 0:
        return _gws_epsilon([], 0, norm, convention, failure_value, with_volume)
    if mixed:
        per = _per_contact(mu, soft, torsional_mu, n_contacts)
        sets = _mixed_wrench_sets(prep, per, tangents)
        return _gws_epsilon(
            sets,
            n_contacts,
            norm,
            convention,
            failure_value,
            with_volume,
            dedupe=bool(np.any(per[0] == 0.0)),
        )
    W = _contact_wrench_sets(p, n, c, ts, mu_s, n_edges, convention, soft_s, tmu, tangents)
    # cone edges of one contact are distinct for mu > 0; duplicates then only come from
    # coincident contacts, which qhull tolerates, so deduplicate only the mu = 0 case
    return _gws_epsilon(
        list(W), n_contacts, norm, convention, failure_value, with_volume, dedupe=mu_s == 0.0
    )


def epsilon_batch(
    contact_sets,
    *,
    center,
    torque_scale,
    n_threads: int = 1,
    contact: str = "hard",
    hand=None,
    **kwargs,
) -> list[EpsilonResult]:
    """:func:`epsilon` over many grasps of one object.

    Parameters
    ----------
    contact_sets : iterable of Contacts or of (points, normals) pairs
        One entry per grasp (ragged: each has its own number of contacts).
    center, torque_scale
        Shared by all grasps (one object).
    n_threads : int
        Worker threads; qhull releases the GIL, so 2 threads use 2 cores.
    contact : 'hard' (default), 'soft' or 'auto'
        Contact model (:mod:`nearcontact.grasp.contact_model`): ``'auto'`` takes each
        contact's friction and soft-finger torsion from its link's declaration in
        ``hand`` (needs Contacts entries); ``'soft'`` is ``soft=True``.
    hand : HandModel, optional
        The hand that made the contacts (needed for ``'auto'``).
    **kwargs
        Any other :func:`epsilon` keyword (``mu``, ``norm``, ``failure_value``, ...).

    Returns
    -------
    list of EpsilonResult, in input order.
    """
    from .contact_model import check_contact_model, contact_parameters, declares_contacts

    contact = check_contact_model(contact)
    per_link = contact == "auto" and hand is not None and declares_contacts(hand)
    if contact == "auto" and hand is None:
        raise GraspError("epsilon_batch: contact='auto' needs the hand")
    if contact == "soft":
        kwargs["soft"] = True
    mu = kwargs.pop("mu", DEFAULT_MU)
    items = []
    for i, item in enumerate(contact_sets):
        if isinstance(item, Contacts):
            extra = contact_parameters(hand, item, model="auto", mu=mu) if per_link else {"mu": mu}
            items.append((item.points, item.normals, extra))
        elif per_link:
            raise GraspError(f"contact_sets[{i}]: contact='auto' needs Contacts (their links)")
        else:
            try:
                pts, nrm = item
            except (TypeError, ValueError) as exc:
                raise GraspError(
                    f"contact_sets[{i}] must be a Contacts or a (points, normals) pair"
                ) from exc
            items.append((pts, nrm, {"mu": mu}))

    def one(pn):
        return epsilon(pn[0], pn[1], center=center, torque_scale=torque_scale, **pn[2], **kwargs)

    n_threads = int(n_threads)
    if n_threads <= 1 or len(items) < 2:
        return [one(pn) for pn in items]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=n_threads) as ex:
        return list(ex.map(one, items))
