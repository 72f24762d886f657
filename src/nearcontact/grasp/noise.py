"""The paper's noise model (IV-A.2) and the expected epsilon over its variations.

Pose noise
    The paper moves the *object* relative to the gripper; we apply the equivalent
    perturbation to the hand pose, **expressed in the hand frame**: a variation is
    ``T_object_hand @ dT`` with ``dT = [R(roll, pitch, yaw) | t]``, i.e. the hand is
    rotated about its palm centre by ``R = Rz(yaw) Ry(pitch) Rx(roll)`` and translated by
    ``t`` (hand-frame coordinates). The hand frame's ``x`` and ``y`` are "side to side",
    ``z`` is "outward" / along the hand (the approach direction).

Translation sigmas ("sigma = 0.02 of the available range")
    The *range* of an axis is the full width of the interval the paper quotes:
    ``-2.5 .. 2.5 cm`` side to side is a range of 5 cm, "5 cm outward" a range of 5 cm.
    Each translation component is Gaussian, zero mean, ``sigma = 0.02 * range``:

    =========  ==========================  ================  ===================
    hand       side-to-side (x, y) range   outward (z) range sigma x, y / z
    =========  ==========================  ================  ===================
    pr2        5 cm (+-2.5 cm)             5 cm              1.0 mm / 1.0 mm
    barrett    10 cm (+-5 cm)              5 cm              2.0 mm / 1.0 mm
    shadow     4 cm (+-2 cm)               5 cm              0.8 mm / 1.0 mm
    =========  ==========================  ================  ===================

    Orientation noise: roll, pitch and yaw each Gaussian with ``sigma = 0.1 rad``.
    ``n_translations = 20`` translations and ``n_orientations = 64`` orientations are
    drawn and combined (Cartesian product: 1,280 pose variations, translation-major:
    variation ``i * 64 + j`` uses translation ``i`` and orientation ``j``), at ``q0``.

Joint noise
    ``n_joint = 150`` variations of the nominal pose with every DOF perturbed by a
    Gaussian of ``sigma = 0.1 rad`` (Barrett and Shadow; none for the PR2), clipped to
    the DOF limits (so a DOF at a limit, e.g. the Barrett spread at 0, is perturbed one
    way only). They follow the pose variations in the output: 1,430 in all.

Determinism
    :meth:`NoiseModel.sample` draws, from the given generator and in this order, the
    translations ``(n_translations, 3)``, the orientations ``(n_orientations, 3)`` and the
    joint offsets ``(n_joint, n_dof)``; the same seed gives the same variations.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..conventions import as_transforms, make_transform, rpy_to_matrix
from ..errors import ConfigurationError, GraspError
from .quality import EpsilonSettings

__all__ = ["NoiseModel", "ExpectedEpsilon", "expected_epsilon", "HAND_NOISE"]

#: Per-hand (side-to-side range, outward range, joint noise) in metres / bool.
_log = logging.getLogger(__name__)

HAND_NOISE = {
    "pr2": (0.05, 0.05, False),
    "barrett": (0.10, 0.05, True),
    "shadow": (0.04, 0.05, True),
}


@dataclass(frozen=True)
class NoiseModel:
    """Pose and joint noise of the paper (module docstring for the exact model).

    Attributes
    ----------
    side_range : float, metres
        Full side-to-side range (hand x and y).
    outward_range : float, metres
        Full outward range (hand z).
    range_fraction : float
        Translation sigma as a fraction of the range (0.02).
    orientation_sigma : (3,) float, radians
        Roll, pitch, yaw sigmas (0.1 each).
    n_translations, n_orientations : int
        Pose variations = their product.
    n_joint : int
        Joint variations (0 disables joint noise).
    joint_sigma : float, radians (or metres for prismatic DOFs)
        Per-DOF sigma of the joint variations.
    hand : str or None
        Name of the hand the defaults came from.
    """

    side_range: float = 0.10
    outward_range: float = 0.05
    range_fraction: float = 0.02
    orientation_sigma: tuple = (0.1, 0.1, 0.1)
    n_translations: int = 20
    n_orientations: int = 64
    n_joint: int = 150
    joint_sigma: float = 0.1
    hand: str | None = field(default=None, compare=False)

    def __post_init__(self):
        for name in ("side_range", "outward_range", "range_fraction", "joint_sigma"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigurationError(
                    f"NoiseModel.{name} must be a finite number >= 0, got {v!r}"
                )
        sig = tuple(float(x) for x in np.broadcast_to(self.orientation_sigma, (3,)))
        if not all(math.isfinite(x) and x >= 0 for x in sig):
            raise ConfigurationError(f"NoiseModel.orientation_sigma must be >= 0, got {sig}")
        object.__setattr__(self, "orientation_sigma", sig)
        for name in ("n_translations", "n_orientations", "n_joint"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and v >= 0):
                raise ConfigurationError(f"NoiseModel.{name} must be an integer >= 0, got {v!r}")

    @classmethod
    def for_hand(cls, hand, **overrides) -> NoiseModel:
        """The paper's noise for ``"pr2"``, ``"barrett"`` or ``"shadow"`` (a name or a
        HandModel); ``overrides`` replace fields (e.g. ``n_joint=0``)."""
        name = hand if isinstance(hand, str) else getattr(hand, "name", None)
        if name not in HAND_NOISE:
            raise ConfigurationError(
                f"no paper noise model for hand {name!r}; known: {sorted(HAND_NOISE)} "
                "(build a NoiseModel(...) yourself)"
            )
        side, out, joints = HAND_NOISE[name]
        base = cls(side_range=side, outward_range=out, n_joint=150 if joints else 0, hand=name)
        return replace(base, **overrides) if overrides else base

    @property
    def translation_sigma(self) -> np.ndarray:
        """``(3,)`` metres: sigma of the hand-frame x, y, z translation."""
        s = self.range_fraction
        return np.array([s * self.side_range, s * self.side_range, s * self.outward_range])

    @property
    def n_pose(self) -> int:
        return self.n_translations * self.n_orientations

    @property
    def n_variations(self) -> int:
        return self.n_pose + self.n_joint

    def sample(self, T_object_hand, q0, rng: np.random.Generator, dof_limits=None):
        """Variations of one grasp.

        Parameters
        ----------
        T_object_hand : (4, 4) float
            Nominal hand pose in the object frame.
        q0 : (n_dof,) float
            Nominal pre-shape.
        rng : numpy.random.Generator
        dof_limits : (n_dof, 2) float, optional
            Joint-noise values are clipped to these.

        Returns
        -------
        T : (M, 4, 4) float
            Hand poses, ``M = n_variations`` (pose variations first, then joint ones).
        q : (M, n_dof) float
            Pre-shapes (``q0`` for the pose variations).
        """
        if not isinstance(rng, np.random.Generator):
            raise GraspError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        T0 = as_transforms(T_object_hand, "T_object_hand")
        if len(T0) != 1:
            raise GraspError(f"sample() takes one nominal pose (4, 4), got {len(T0)}")
        T0 = T0[0]
        try:
            q0 = np.asarray(q0, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(f"q0 is not numeric: {exc}") from None
        if not np.all(np.isfinite(q0)):
            raise ConfigurationError("q0 contains NaN/inf")
        t = rng.normal(0.0, 1.0, (self.n_translations, 3)) * self.translation_sigma
        rpy = rng.normal(0.0, 1.0, (self.n_orientations, 3)) * np.asarray(self.orientation_sigma)
        dq = rng.normal(0.0, self.joint_sigma, (self.n_joint, len(q0)))
        R = rpy_to_matrix(rpy)  # (No, 3, 3)
        dT = make_transform(R[None, :, :, :], t[:, None, :]).reshape(-1, 4, 4)
        T_pose = T0 @ dT
        T = np.concatenate([T_pose, np.broadcast_to(T0, (self.n_joint, 4, 4))])
        qj = q0 + dq
        if dof_limits is not None:
            lim = np.asarray(dof_limits, dtype=np.float64)
            clipped = np.clip(qj, lim[:, 0], lim[:, 1])
            if _log.isEnabledFor(logging.DEBUG) and qj.size:
                _log.debug(
                    "NoiseModel.sample: %d of %d joint-noise values clipped to the DOF limits",
                    int(np.count_nonzero(clipped != qj)),
                    qj.size,
                )
            qj = clipped
        q = np.concatenate([np.broadcast_to(q0, (self.n_pose, len(q0))), qj])
        return np.ascontiguousarray(T), np.ascontiguousarray(q)


@dataclass
class ExpectedEpsilon:
    """Epsilon over the noise variations of one grasp.

    Attributes
    ----------
    mean, variance, std : float
        Over all ``M`` variations (failures count with the failure value; population
        variance, ``ddof = 0``).
    values : (M,) float
        Epsilon per variation.
    reasons : (M,) object
        :class:`~nearcontact.grasp.quality.EpsilonResult` reason per variation.
    n_force_closure : int
    T_object_hand : (M, 4, 4) float
    q0 : (M, n_dof) float
        The variations closed.
    closing : ClosingResult or None
        Only with ``keep_closing=True``.
    """

    mean: float
    variance: float
    std: float
    values: np.ndarray
    reasons: np.ndarray
    n_force_closure: int
    T_object_hand: np.ndarray
    q0: np.ndarray
    closing: object = None

    @property
    def n(self) -> int:
        return len(self.values)


def _nominal_q0(hand, q0) -> np.ndarray:
    """The nominal pre-shape ``(n_dof,)``; limits policy "raise", as :func:`close_hand`
    (which closes the pose variations at ``q0``)."""
    if q0 is None:
        return hand.open_configuration()
    q = hand.validate_q(q0, "raise", name="q0")
    if len(q) != 1:
        raise ConfigurationError(
            f"q0 must be one configuration ({hand.n_dof},), got {np.shape(q0)}"
        )
    return q[0]


def _split_settings(epsilon_settings, kwargs):
    """``(EpsilonSettings, close_hand keywords)``: the keywords naming a field of
    :class:`~nearcontact.grasp.quality.EpsilonSettings` override ``epsilon_settings``."""
    if epsilon_settings is None:
        epsilon_settings = EpsilonSettings()
    elif not isinstance(epsilon_settings, EpsilonSettings):
        raise GraspError(
            f"epsilon_settings must be an EpsilonSettings, got {type(epsilon_settings).__name__}"
        )
    names = {f.name for f in fields(EpsilonSettings)}
    overrides = {k: v for k, v in kwargs.items() if k in names}
    closing_kwargs = {k: v for k, v in kwargs.items() if k not in names}
    if overrides:
        epsilon_settings = replace(epsilon_settings, **overrides)
    return epsilon_settings, closing_kwargs


def _log_initial_collisions(res, start: int) -> None:
    """DEBUG: how many variations of a closing batch started in collision."""
    if _log.isEnabledFor(logging.DEBUG):
        n = int(np.count_nonzero(res.initial_collision))
        if n:
            _log.debug(
                "expected_epsilon: %d of the %d variations from index %d start in collision",
                n,
                len(res.initial_collision),
                start,
            )


def expected_epsilon(
    hand,
    obj,
    T_object_hand,
    q0=None,
    noise: NoiseModel | None = None,
    rng: np.random.Generator | None = None,
    *,
    epsilon_settings: EpsilonSettings | None = None,
    torque_scale: float | None = None,
    batch_size: int = 2048,
    n_threads: int = 2,
    keep_closing: bool = False,
    progress: bool = False,
    **kwargs,
) -> ExpectedEpsilon:
    """Close every noise variation of one grasp and average epsilon (paper IV-A).

    Parameters
    ----------
    hand : HandModel
    obj : trimesh.Trimesh, str or PreparedObject
    T_object_hand : (4, 4) float
        Nominal pose.
    q0 : (n_dof,) float, optional
        Nominal pre-shape (default ``hand.open_configuration()``).
    noise : NoiseModel, optional
        Default ``NoiseModel.for_hand(hand)``.
    rng : numpy.random.Generator, optional
        Default ``numpy.random.default_rng(0)`` (deterministic).
    epsilon_settings : EpsilonSettings, optional
        Friction, cone edges, norm, convention and failure value of
        :func:`~nearcontact.grasp.quality.epsilon` (default ``EpsilonSettings()``: mu
        0.4, 8 edges, L1, GraspIt!, failure 0).
    torque_scale : float, optional
        Default GraspIt!'s ``1 / obj.max_radius``; torques about ``obj.center_of_mass``.
    batch_size : int
        Variations closed per batch.
    n_threads : int
        Threads for the epsilon hulls.
    keep_closing : bool
        Keep the :class:`~nearcontact.grasp.closing.ClosingResult` of all variations.
    progress : bool
        Show a tqdm progress bar over the variations.
    **kwargs
        A field of :class:`~nearcontact.grasp.quality.EpsilonSettings` (``mu``,
        ``n_edges``, ``norm``, ``convention``, ``failure_value``) overrides
        ``epsilon_settings`` (so ``expected_epsilon(..., mu=0.5)`` works); any other
        keyword is passed to :func:`~nearcontact.grasp.closing.close_hand`
        (``threshold``, ...).

    Returns
    -------
    ExpectedEpsilon
    """
    from ..geometry.prepared import as_prepared
    from .closing import ClosingResult, close_hand
    from .quality import epsilon_batch

    settings, closing_kwargs = _split_settings(epsilon_settings, kwargs)
    obj = as_prepared(obj)
    if noise is None:
        noise = NoiseModel.for_hand(hand)
    if rng is None:
        rng = np.random.default_rng(0)
    q0 = _nominal_q0(hand, q0)
    T, Q = noise.sample(T_object_hand, q0, rng, dof_limits=hand.dof_limits)
    M = len(T)
    scale = (1.0 / obj.max_radius) if torque_scale is None else float(torque_scale)
    closing_kwargs.setdefault("record_trajectory", keep_closing)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=M, desc="expected epsilon", unit="grasp")
    values = np.zeros(M)
    reasons = np.empty(M, dtype=object)
    results = []
    try:
        for s in range(0, M, max(int(batch_size), 1)):
            e = min(s + int(batch_size), M)
            res = close_hand(hand, obj, T[s:e], Q[s:e], **closing_kwargs)
            _log_initial_collisions(res, s)
            eps = epsilon_batch(
                res.contacts,
                center=obj.center_of_mass,
                torque_scale=scale,
                n_threads=n_threads,
                contact=settings.contact,
                hand=hand,
                **settings.as_kwargs(),
            )
            values[s:e] = [r.value for r in eps]
            reasons[s:e] = [r.reason for r in eps]
            if keep_closing:
                results.append(res)
            if bar is not None:
                bar.update(e - s)
    finally:
        if bar is not None:
            bar.close()
    closing = None
    if keep_closing and results:
        closing = results[0] if len(results) == 1 else _concat_results(ClosingResult, results)
    return ExpectedEpsilon(
        mean=float(values.mean()) if M else math.nan,
        variance=float(values.var()) if M else math.nan,
        std=float(values.std()) if M else math.nan,
        values=values,
        reasons=reasons,
        n_force_closure=int(np.sum(reasons == "ok")),
        T_object_hand=T,
        q0=Q,
        closing=closing,
    )


def _concat_results(cls, results):
    """Concatenate ClosingResults along the batch (trajectories padded to the longest)."""
    kw = {}
    for name in cls.__dataclass_fields__:
        vals = [getattr(r, name) for r in results]
        if name in ("contacts", "raw_contacts"):
            kw[name] = [c for v in vals for c in v]
        elif name == "n_iterations":
            kw[name] = max(vals)
        elif name == "trajectory_t":
            kw[name] = max(vals, key=lambda v: -1 if v is None else len(v))
        elif name in ("trajectory", "trajectory_q"):
            if vals[0] is None:
                kw[name] = None
            else:
                T = max(v.shape[1] for v in vals)
                kw[name] = np.concatenate(
                    [
                        np.concatenate([v, np.repeat(v[:, -1:], T - v.shape[1], axis=1)], 1)
                        for v in vals
                    ]
                )
        else:
            kw[name] = np.concatenate(vals)
    return cls(**kw)
