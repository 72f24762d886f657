"""The planner's search space: hand orientation, aim offset, standoff and pre-shape.

A candidate grasp is the tuple

``R`` (3, 3)
    The hand orientation in the object frame. Its third column is the **approach
    direction** (the hand's ``+z``, toward the object), a point on the sphere of
    directions around the object; the rotation about it is the **roll**. Sampled
    uniformly on SO(3) (a uniform direction on the sphere, or on the cap
    ``approach_z <= max_approach_z`` with a table, and a uniform roll) and perturbed by
    ``R' = Exp(w) R`` with ``w`` an isotropic Gaussian rotation vector (object frame),
    so the search has no singularity at the poles (a direction + roll chart has one).
``offset`` (2,) metres
    Where the approach line passes the object's centre of mass, in the hand's ``x``
    and ``y``: ``|offset_i| <= max_offset`` (default ``0.25 * max_radius``, as
    :func:`~nearcontact.grasp.sampling.nominal_grasps`).
``standoff`` metres
    Extra back-off along ``-z`` from the closest collision-free pre-grasp on the
    approach line, in ``[min_standoff, max(min_standoff, max_standoff)]`` (default
    ``[0, 2 cm]``; a ``min_standoff`` above the pose noise a grasp will be executed
    with keeps the open hand clear of the object under that noise). The pre-grasp itself is
    :func:`~nearcontact.grasp.sampling.place_grasps`, the placement step of the
    nominal grasps: palm 5 mm before the surface, backed off until every link of the
    open hand is 1 mm clear of the object (and, with a table, the hand clear of it).
``z`` (k,)
    Coordinates of a low-dimensional **pre-shape** space (:class:`PreshapeSpace`),
    mapped to ``q0`` affinely and clipped to the DOF limits.

Pre-shape spaces (:func:`preshape_space`)
-----------------------------------------
``barrett``
    ``spread`` in radians, ``[0, pi/3]`` by default; the three finger flexions stay open
    (GraspIt!'s Barrett pre-shapes only change the spread). The default range is that of
    the nominal pre-shapes (:func:`~nearcontact.grasp.sampling.preshapes`: 0, 30 and 60
    degrees), which datasets -- and so a CNN trained on them -- cover: a search
    maximises a learned metric's errors wherever it leaves the training distribution.
    ``preshape_bounds={"spread": (0, math.pi)}`` opens the DOF's whole range.
``pr2``
    ``opening``: the gripper gap as a fraction of its open value, ``[0.25, 1]``
    (2.25 to 9 cm).
``shadow`` -- three synergies (``q0 = q_open + sum_i z_i s_i``, clipped):

    ``flex`` in ``[0, 0.3]``
        The hand's closing direction restricted to the finger flexions and the thumb's
        flexion (``xxJ3``, ``xxJ0``, ``THJ2``, ``THJ1``; each its travel from the open
        pre-shape to the limit it closes to): a pre-curl that shrinks the aperture for
        small objects, the first eigengrasp of human grasping data.
    ``opposition`` in ``[0, 1]``
        The thumb's base rotation ``THJ5`` from 0 to its upper limit (60 deg) with its
        opposition ``THJ4`` pre-set to 0.5 rad: at 1 the thumb faces the fingers (the
        half-closed thumb tip comes within 4.7 cm of the middle fingertip instead of
        6.6 cm at 0, measured on the built-in model). The open pre-shape keeps the thumb
        in the palm plane, which suits flat power grasps only.
    ``spread`` in ``[0, 1]``
        Finger abduction: ``FFJ4``, ``RFJ4``, ``LFJ4`` to ``-20 deg * spread`` (their
        axes make this fan the first, ring and little fingers away from the middle one,
        which stays): wider coverage for large objects.

    Why synergies: the Shadow hand has 20 DOFs, 8 of which do not close (wrist,
    abduction, thumb rotation); searching all of them wastes a budget of a few hundred
    closings on wrist angles and finger splay that the auto-grasp then overrides. The
    three directions above are built from the built-in hand's open pre-shape and its
    closing directions (``dof_velocities``) plus the two static DOF groups that change
    which grasps are reachable (thumb rotation, finger abduction); the wrist stays at 0.
any other hand (a model file)
    ``preclose`` in ``[0, 0.3]``: the closing DOFs moved that fraction of the way from
    the open pre-shape to the limits they close to (0 = open), plus up to two static
    DOFs (closing velocity 0) with the widest ranges, each over its range (named after
    the DOF). A hand whose loader could not infer closing semantics (all velocities 1)
    gets ``preclose`` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..conventions import axis_angle_to_matrix, look_at_transform
from ..errors import ConfigurationError

__all__ = [
    "PreshapeSpace",
    "preshape_space",
    "SearchSpace",
    "Candidates",
    "random_rotations",
    "perturb_rotations",
    "rotation_angle",
    "approach_roll",
]


@dataclass(frozen=True)
class PreshapeSpace:
    """An affine pre-shape space: ``q0 = clip(base + z @ directions, dof limits)``.

    Attributes
    ----------
    names : tuple of str (k)
        Coordinate names.
    base : (n_dof,) float
        The pre-shape at ``z = 0``.
    directions : (k, n_dof) float
        One row per coordinate (DOF units per unit of ``z``).
    low, high : (k,) float
        Bounds of ``z``.
    lower, upper : (n_dof,) float
        The hand's DOF limits (``q0`` is clipped to them).
    kind : str
        ``"barrett"``, ``"pr2"``, ``"shadow-synergies"`` or ``"generic"``.
    """

    names: tuple
    base: np.ndarray
    directions: np.ndarray
    low: np.ndarray
    high: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    kind: str

    @property
    def dim(self) -> int:
        return len(self.names)

    def q0(self, z) -> np.ndarray:
        """Pre-shapes ``(B, n_dof)`` of coordinates ``z`` ``(B, k)`` (clipped to the bounds)."""
        z = np.clip(np.asarray(z, dtype=np.float64).reshape(-1, self.dim), self.low, self.high)
        return np.clip(self.base + z @ self.directions, self.lower, self.upper)

    def sample(self, n: int, rng) -> np.ndarray:
        """``(n, k)`` coordinates uniform in the bounds."""
        return rng.uniform(self.low, self.high, size=(int(n), self.dim))

    def describe(self) -> dict:
        return {
            "kind": self.kind,
            "names": list(self.names),
            "low": self.low.tolist(),
            "high": self.high.tolist(),
        }


def _space(hand, names, base, dirs, low, high, kind) -> PreshapeSpace:
    lim = np.asarray(hand.dof_limits, dtype=np.float64)
    return PreshapeSpace(
        tuple(names),
        np.asarray(base, dtype=np.float64),
        np.asarray(dirs, dtype=np.float64).reshape(len(names), hand.n_dof),
        np.asarray(low, dtype=np.float64),
        np.asarray(high, dtype=np.float64),
        lim[:, 0].copy(),
        lim[:, 1].copy(),
        kind,
    )


def _closing_target(hand) -> np.ndarray:
    vel = np.asarray(hand.dof_velocities, dtype=np.float64)
    lim = np.asarray(hand.dof_limits, dtype=np.float64)
    return np.where(vel > 0, lim[:, 1], np.where(vel < 0, lim[:, 0], 0.0))


def _shadow(hand, q_open) -> PreshapeSpace:
    idx = {n: i for i, n in enumerate(hand.dof_names)}
    lim = np.asarray(hand.dof_limits, dtype=np.float64)
    vel = np.asarray(hand.dof_velocities, dtype=np.float64)
    flex = np.zeros(hand.n_dof)
    for n, i in idx.items():
        if vel[i] != 0 and n not in ("THJ4",):
            flex[i] = _closing_target(hand)[i] - q_open[i]
    opp = np.zeros(hand.n_dof)
    opp[idx["THJ5"]] = lim[idx["THJ5"], 1] - q_open[idx["THJ5"]]
    opp[idx["THJ4"]] = 0.5
    spread = np.zeros(hand.n_dof)
    for n in ("FFJ4", "RFJ4", "LFJ4"):
        spread[idx[n]] = math.radians(-20.0)
    return _space(
        hand,
        ("flex", "opposition", "spread"),
        q_open,
        [flex, opp, spread],
        [0.0, 0.0, 0.0],
        [0.3, 1.0, 1.0],
        "shadow-synergies",
    )


def _generic(hand, q_open) -> PreshapeSpace:
    vel = np.asarray(hand.dof_velocities, dtype=np.float64)
    lim = np.asarray(hand.dof_limits, dtype=np.float64)
    target = _closing_target(hand)
    names, dirs, low, high = [], [], [], []
    closing = vel != 0
    if closing.any():
        names.append("preclose")
        dirs.append(np.where(closing, target - q_open, 0.0))
        low.append(0.0)
        high.append(0.3)
    static = np.flatnonzero(~closing & (lim[:, 1] - lim[:, 0] > 1e-9))
    widest = static[np.argsort(-(lim[static, 1] - lim[static, 0]), kind="stable")][:2]
    base = q_open.copy()
    for d in widest:
        e = np.zeros(hand.n_dof)
        e[d] = 1.0
        base[d] = 0.0
        names.append(str(hand.dof_names[d]))
        dirs.append(e)
        low.append(lim[d, 0])
        high.append(lim[d, 1])
    if not names:
        raise ConfigurationError(f"hand '{hand.name}' has no DOF to pre-shape")
    return _space(hand, names, base, dirs, low, high, "generic")


def preshape_space(hand, bounds=None) -> PreshapeSpace:
    """The pre-shape space of ``hand`` (module docstring, "Pre-shape spaces").

    ``bounds`` ``{name: (low, high)}`` replaces the default bounds of named coordinates
    (an unknown name or an empty interval is a :class:`ConfigurationError`).
    """
    space = _preshape_space(hand)
    if not bounds:
        return space
    low, high = space.low.copy(), space.high.copy()
    for name, (lo, hi) in dict(bounds).items():
        if name not in space.names:
            raise ConfigurationError(
                f"pre-shape coordinate {name!r} is not one of hand '{hand.name}': "
                f"{', '.join(space.names)}"
            )
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
            raise ConfigurationError(
                f"pre-shape bounds for {name!r} must be lo <= hi, got {lo, hi}"
            )
        k = space.names.index(name)
        low[k], high[k] = float(lo), float(hi)
    return replace(space, low=low, high=high)


def _preshape_space(hand) -> PreshapeSpace:
    q_open = np.asarray(hand.open_configuration(), dtype=np.float64)
    names = list(hand.dof_names)
    if hand.name == "barrett" and "spread" in names:
        k = names.index("spread")
        e = np.zeros(hand.n_dof)
        e[k] = 1.0
        base = q_open.copy()
        base[k] = 0.0
        lo, hi = hand.dof_limits[k]
        return _space(hand, ("spread",), base, [e], [lo], [min(hi, math.pi / 3)], "barrett")
    if hand.name == "pr2" and hand.n_dof == 1:
        target = _closing_target(hand)
        # q = target + a (q_open - target), a = opening in [0.25, 1]
        return _space(
            hand, ("opening",), target, [q_open - target], [0.25], [1.0], "pr2"
        )  # fmt: skip
    if hand.name == "shadow" and {"THJ5", "THJ4", "FFJ4", "RFJ4", "LFJ4"} <= set(names):
        return _shadow(hand, q_open)
    return _generic(hand, q_open)


# --------------------------------------------------------------------------- rotations
def _skew(w: np.ndarray) -> np.ndarray:
    K = np.zeros(w.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -w[..., 2], w[..., 1]
    K[..., 1, 0], K[..., 1, 2] = w[..., 2], -w[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -w[..., 1], w[..., 0]
    return K


def _exp(w: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation matrices ``(B, 3, 3)`` of rotation vectors ``(B, 3)``."""
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    K = _skew(w)
    small = th < 1e-12
    a = np.where(small, 1.0, np.sin(th) / np.where(small, 1.0, th))
    b = np.where(small, 0.5, (1 - np.cos(th)) / np.where(small, 1.0, th**2))
    return np.eye(3) + a * K + b * (K @ K)


def rotation_angle(R_a, R_b) -> np.ndarray:
    """Geodesic angles (radians) between rotations ``R_a`` and ``R_b`` ``(..., 3, 3)``."""
    tr = np.einsum("...ij,...ij->...", R_a, R_b)  # trace(R_a^T R_b)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def random_rotations(n: int, rng, max_approach_z: float = 1.0) -> np.ndarray:
    """``(n, 3, 3)`` hand orientations: approach (``+z``) uniform on the sphere (or the cap
    ``approach_z <= max_approach_z``), roll uniform; uniform on SO(3) for the sphere."""
    n = int(n)
    c = float(np.clip(max_approach_z, -1.0, 1.0))
    zc = rng.uniform(-1.0, c, n)  # uniform on the sphere: z uniform, azimuth uniform
    phi = rng.uniform(0.0, 2 * math.pi, n)
    s = np.sqrt(np.maximum(0.0, 1.0 - zc**2))
    d = np.stack([s * np.cos(phi), s * np.sin(phi), zc], axis=1)
    roll = rng.uniform(0.0, 2 * math.pi, n)
    R = np.empty((n, 3, 3))
    for i in range(n):
        R[i] = look_at_transform(np.zeros(3), d[i])[:3, :3] @ axis_angle_to_matrix(
            np.array([0.0, 0.0, 1.0]), roll[i]
        )
    return R


def perturb_rotations(R, sigma: float, rng) -> np.ndarray:
    """``Exp(w) R`` with ``w ~ N(0, sigma^2 I)`` (object-frame rotation vectors, radians)."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    w = rng.normal(0.0, float(sigma), size=(len(R), 3))
    return _exp(w) @ R


def approach_roll(R) -> tuple[np.ndarray, np.ndarray]:
    """Approach direction ``(B, 3)`` and roll ``(B,)`` radians in ``[0, 2 pi)`` of hand
    orientations ``R`` ``(B, 3, 3)``: the roll is the angle about the approach from the
    ``x`` axis of :func:`~nearcontact.conventions.look_at_transform` (hint ``+z``) to the
    hand's ``x``."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    d = R[:, :, 2]
    roll = np.empty(len(R))
    for i in range(len(R)):
        R0 = look_at_transform(np.zeros(3), d[i])[:3, :3]
        x = R0.T @ R[i, :, 0]
        roll[i] = math.atan2(x[1], x[0]) % (2 * math.pi)
    return d, roll


# --------------------------------------------------------------------------- candidates
def _metres(name: str, value) -> float:
    """``value`` as a finite length >= 0 (metres), else a :class:`ConfigurationError`."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, bool) or not (math.isfinite(v) and v >= 0):
        raise ConfigurationError(f"{name} must be a finite length >= 0 metres, got {value!r}")
    return v


@dataclass
class Candidates:
    """A batch of candidate parameters (module docstring).

    R : (B, 3, 3); offset : (B, 2) metres; standoff : (B,) metres; z : (B, k).
    """

    R: np.ndarray
    offset: np.ndarray
    standoff: np.ndarray
    z: np.ndarray

    def __len__(self) -> int:
        return len(self.R)

    def take(self, idx) -> Candidates:
        return Candidates(self.R[idx], self.offset[idx], self.standoff[idx], self.z[idx])

    @staticmethod
    def concat(parts) -> Candidates:
        parts = list(parts)
        return Candidates(
            np.concatenate([p.R for p in parts]),
            np.concatenate([p.offset for p in parts]),
            np.concatenate([p.standoff for p in parts]),
            np.concatenate([p.z for p in parts]),
        )


@dataclass(frozen=True)
class SearchSpace:
    """Bounds of the search (module docstring) for one hand and object.

    Attributes
    ----------
    preshape : PreshapeSpace
    max_offset : float, metres
    max_standoff : float, metres
        Upper bound of the standoff (never below ``min_standoff``).
    max_approach_z : float
        Largest ``+z`` component of the approach direction of the initial population
        (1: the whole sphere; with a table 0.25: from above or the side, up to ~15 deg
        upward).
    min_standoff : float, metres
        Lower bound of the standoff (0: the pre-grasp may sit at the placement's 1 mm
        clearance).
    """

    preshape: PreshapeSpace
    max_offset: float
    max_standoff: float
    max_approach_z: float = 1.0
    min_standoff: float = 0.0

    @classmethod
    def for_grasp(
        cls, hand, obj, *, max_offset=None, max_standoff=0.02, min_standoff=0.0, table=False,
        preshape_bounds=None,
    ) -> SearchSpace:  # fmt: skip
        """The space of ``hand`` around ``obj``: offsets up to ``max_offset`` (metres,
        default ``0.25 * obj.max_radius``), standoffs in ``[min_standoff,
        max(min_standoff, max_standoff)]`` (metres), the approach cap of a table and the
        pre-shape space with ``preshape_bounds`` (:func:`preshape_space`). A bound that is
        negative or not finite is a :class:`ConfigurationError`."""
        off = 0.25 * float(obj.max_radius) if max_offset is None else float(max_offset)
        if not (np.isfinite(off) and off >= 0):
            raise ConfigurationError(f"max_offset must be >= 0 metres, got {max_offset!r}")
        lo, hi = _metres("min_standoff", min_standoff), _metres("max_standoff", max_standoff)
        ps = preshape_space(hand, preshape_bounds)
        return cls(ps, off, max(lo, hi), 0.25 if table else 1.0, lo)

    def sample(self, n: int, rng) -> Candidates:
        """``n`` candidates drawn uniformly over the space."""
        n = int(n)
        return Candidates(
            random_rotations(n, rng, self.max_approach_z),
            rng.uniform(-self.max_offset, self.max_offset, size=(n, 2)),
            rng.uniform(self.min_standoff, self.max_standoff, size=n),
            self.preshape.sample(n, rng),
        )

    def perturb(self, parents: Candidates, scale: float, rng) -> Candidates:
        """Gaussian moves of ``parents``: rotation ``sigma = 0.6 * scale`` rad, offset
        ``scale * max_offset``, standoff ``scale * (max_standoff - min_standoff)``,
        pre-shape ``scale`` times each coordinate's range; clipped to the bounds."""
        n = len(parents)
        ps = self.preshape
        standoff_range = self.max_standoff - self.min_standoff  # exact for min 0
        z = parents.z + rng.normal(size=(n, ps.dim)) * (scale * (ps.high - ps.low))
        return Candidates(
            perturb_rotations(parents.R, 0.6 * scale, rng),
            np.clip(
                parents.offset + rng.normal(0.0, scale * self.max_offset + 1e-12, (n, 2)),
                -self.max_offset,
                self.max_offset,
            ),
            np.clip(
                parents.standoff + rng.normal(0.0, scale * standoff_range + 1e-12, n),
                self.min_standoff,
                self.max_standoff,
            ),
            np.clip(z, ps.low, ps.high),
        )

    def start_poses(self, obj, cand: Candidates, reach) -> np.ndarray:
        """``(B, 4, 4)`` poses on each candidate's approach line, outside the object:
        the palm ``max_radius + reach + 2 cm`` before the aim point
        ``com + R[:, :, :2] @ offset``."""
        com = np.asarray(obj.center_of_mass, dtype=np.float64)
        start = float(obj.max_radius) + np.asarray(reach, dtype=np.float64) + 0.02
        T = np.tile(np.eye(4), (len(cand), 1, 1))
        T[:, :3, :3] = cand.R
        aim = com + np.einsum("bij,bj->bi", cand.R[:, :, :2], cand.offset)
        T[:, :3, 3] = aim - cand.R[:, :, 2] * np.broadcast_to(start, (len(cand),))[:, None]
        return T

    def describe(self) -> dict:
        return {
            "preshape": self.preshape.describe(),
            "max_offset": self.max_offset,
            "min_standoff": self.min_standoff,
            "max_standoff": self.max_standoff,
            "max_approach_z": self.max_approach_z,
        }
