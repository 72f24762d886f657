"""The shake test's settings: one frozen :class:`ShakeConfig`, the single source of defaults.

Dataset configs (``physics:`` block, :mod:`nearcontact.data.config`), dataset generation
(:func:`nearcontact.data.generate.shake_labels`) and the ``nearcontact shake`` command all
read their defaults from here. Every field is checked in ``__post_init__``: a bad value
raises :class:`~nearcontact.errors.ConfigurationError` naming the field, before any scene is
built (for example ``timestep = 1`` is refused: the soft-contact solver diverges long before
that, and a diverged trial must not be labelled as a grasp outcome).

This module imports neither numpy nor mujoco (the dataset config reads it).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..errors import ConfigurationError

__all__ = [
    "DECOMPOSITIONS",
    "DEFAULT_CONTACT_TIMECONST",
    "DEFAULT_GRIP_FORCE",
    "DEFAULT_NOSLIP_ITERATIONS",
    "DEFAULT_DENSITY",
    "DEFAULT_TIMESTEP",
    "MAX_TIMESTEP",
    "SCENE_FIELDS",
    "SHAKE_AXES",
    "SUPPORTS",
    "ShakeConfig",
]

#: Default object density (kg/m^3): light wood / 3D-printed plastic.
DEFAULT_DENSITY = 400.0
#: Default physics step (s): 4 ms (a 15 s Barrett trial in ~0.4 s of CPU, half of 2 ms).
DEFAULT_TIMESTEP = 0.004
#: Servo force limit at the fingertip (N). Measured (issue 17, ``docs/physics.md``, 32
#: table-aware nominal Barrett grasps of the physics data set + the 10 best top-down
#: expected-eps grasps of ``cylinder-m``): at 15 N the contact normal forces reach 30-44 N
#: (a contact near the joint gets the torque limit over a shorter lever) and, with the
#: other contact defaults below, the closing still penetrates up to 4.8 mm; at 10 N up to
#: 4.2 mm; at 5 N at most 2.0 mm (median 0.9 mm) and the contact forces stay under 15 N,
#: "a few newtons" per finger as a real Barrett's.
DEFAULT_GRIP_FORCE = 5.0
#: Contact time constant (s; MuJoCo ``solref[0]`` of every hand, object and table geom,
#: damping ratio 1). MuJoCo's soft contact settles at a penetration proportional to
#: ``force x timeconst^2 / effective mass``: a light finger on a 0.1 kg object at the
#: former MuJoCo default of 20 ms penetrated 8-15 mm at 15 N (median 6.8 mm). 8 ms = two
#: default steps, the stiffest MuJoCo accepts at 4 ms (it raises a smaller value to
#: ``2 x timestep``): median 1.8 mm at 15 N, 0.9 mm at 5 N. (2 ms steps with 4 ms give
#: 0.4 mm at 5 N, for twice the CPU, and held no more grasps.)
DEFAULT_CONTACT_TIMECONST = 0.008
#: MuJoCo ``noslip_iterations``: a post-solve that removes the creeping slip of soft
#: friction. Without it a firmly held cylinder crept 20 mm in the hand over a 15 s shake
#: (judged ``"slipped"``); with 4 the 10 best top-down ``cylinder-m`` grasps went from 3 to
#: 8 held at 5 N. Cost: the centred ``cylinder-m`` 15 s trial runs 6,400 instead of 9,400
#: steps per CPU second (same run, shared machine), 0.6 s of CPU per trial.
DEFAULT_NOSLIP_ITERATIONS = 4
#: Largest accepted physics step (s). Measured on the Barrett's centred grasp of
#: ``cylinder-m`` (15 s trial): 2, 4 and 8 ms hold it with at most 6 mm of contact
#: penetration; 10 ms still holds it but penetrates 15 mm; 20 ms penetrates 32 mm and
#: misses the grasp (``no_contact``); 1 s diverges (NaN accelerations) and was labelled
#: ``no_contact`` before this limit.
MAX_TIMESTEP = 0.01
#: Shake-axis names (hand frame): ``"approach"`` = ``"z"`` = the hand's +z.
SHAKE_AXES = ("approach", "x", "y", "z")
#: What holds the object before the grasp (``ShakeConfig.support``): ``"table"`` -- it
#: stands on a table at its lowest vertex; ``"free"`` -- no table, the object floats at
#: the pre-grasp pose with its weight compensated until the fingers have closed.
SUPPORTS = ("table", "free")
#: Object collision geometry choices (see :func:`nearcontact.sim.decompose_convex`).
DECOMPOSITIONS = ("auto", "coacd", "vhacd", "hull")

#: fields that must be finite and >= 0
_NON_NEGATIVE = (
    "duration",
    "lift",
    "amplitude",
    "frequency",
    "torsional",
    "settle_time",
    "hold_time",
    "penetration_tolerance",
    "noise_xyz",
    "noise_rpy",
    "record_hz",
)
#: fields that must be finite and > 0
_POSITIVE = (
    "mu",
    "density",
    "grip_force",
    "closing_speed",
    "closing_speed_linear",
    "max_close_time",
    "stall_velocity",
    "stall_time",
    "lift_time",
    "hold_tolerance",
    "contact_timeconst",
)


@dataclass(frozen=True)
class ShakeConfig:
    """Settings of one shake trial (paper IV-B.1); see :func:`nearcontact.sim.shake_test`.

    Shake protocol
        ``duration`` (s, 15), ``lift`` (m, 0.10), ``amplitude`` (rad, 0.5), ``frequency``
        (Hz, 0.5), ``shake_axis`` (``"approach"``, ``"x"``, ``"y"``, ``"z"`` or a non-zero
        (3,) vector in the hand frame; stored as a name or a unit 3-tuple).
    Scene physics (:data:`SCENE_FIELDS`, used by :func:`nearcontact.sim.build_scene`)
        ``mu`` (Coulomb friction, 0.4), ``density`` (object, kg/m^3, 400), ``timestep``
        (s, 0.004, in ``(0, MAX_TIMESTEP]``), ``grip_force`` (servo force limit at the
        fingertip, N, :data:`DEFAULT_GRIP_FORCE` = 5), ``torsional`` (torsional friction,
        m, 0.002; 0 gives ``condim 3``), ``decomposition`` (:data:`DECOMPOSITIONS`,
        ``"auto"``), ``contact_timeconst`` (s, :data:`DEFAULT_CONTACT_TIMECONST` = 0.008;
        MuJoCo raises it to ``2 x timestep`` when smaller), ``noslip_iterations``
        (:data:`DEFAULT_NOSLIP_ITERATIONS` = 4; 0 = off), ``support`` (:data:`SUPPORTS`,
        ``"table"``: the object stands on a table at its lowest vertex, as in the paper;
        ``"free"``: no table -- the object floats at its pose, its weight compensated
        (MuJoCo ``gravcomp``) through the settle and close phases, and gravity acts on it
        from the lift on, so the lift and the shake judge whether the grasp holds it.
        GraspIt!'s free object; for grasps planned without a table, which may approach
        from below where the table would be).
    Closing
        ``closing_speed`` (rad/s per unit DOF velocity, 1.0), ``closing_speed_linear``
        (m/s, 0.05), ``settle_time`` (s, 0.1), ``max_close_time`` (s, 4.0),
        ``stall_velocity`` (rad/s; x10 m/s for prismatic joints, 0.02), ``stall_time``
        (s, 0.2), ``speed_limited`` (True: a servo's target advances at the closing speed
        and never runs more than its saturation error ahead of its joint, so a finger the
        object lets go of does not spring ahead -- with the former ramp the fingers reached
        6-10 rad/s when a squeezed object escaped; a worm-driven Barrett finger cannot
        outrun its motor).

    The former physics (datasets labelled before issue 17) is ``grip_force=15,
    contact_timeconst=0.02, noslip_iterations=0, speed_limited=False``: it reproduces
    those labels exactly.
    Lift and judgement
        ``lift_time`` (s, 1.0), ``hold_time`` (s, 0.3), ``hold_tolerance`` (m, 0.02),
        ``penetration_tolerance`` (m, 0.002).
    Pose noise
        ``noise_xyz`` (m) and ``noise_rpy`` (rad) Gaussian sigmas applied to the grasp in
        the hand frame, seeded by the trial's ``seed`` (0 = exact pose).
    Run
        ``control_every`` (physics steps per command update, 5), ``record_hz``
        (trajectory samples per second, 50; 0 records none), ``stop_early`` (stop once
        the outcome is decided, True).

    Raises
    ------
    ConfigurationError
        A field out of range, naming it.
    """

    duration: float = 15.0
    lift: float = 0.10
    amplitude: float = 0.5
    frequency: float = 0.5
    shake_axis: str | tuple = "approach"
    mu: float = 0.4
    density: float = DEFAULT_DENSITY
    timestep: float = DEFAULT_TIMESTEP
    grip_force: float = DEFAULT_GRIP_FORCE
    torsional: float = 0.002
    decomposition: str = "auto"
    closing_speed: float = 1.0
    closing_speed_linear: float = 0.05
    settle_time: float = 0.1
    max_close_time: float = 4.0
    stall_velocity: float = 0.02
    stall_time: float = 0.2
    lift_time: float = 1.0
    hold_time: float = 0.3
    hold_tolerance: float = 0.02
    penetration_tolerance: float = 0.002
    noise_xyz: float = 0.0
    noise_rpy: float = 0.0
    control_every: int = 5
    record_hz: float = 50.0
    stop_early: bool = True
    speed_limited: bool = True
    contact_timeconst: float = DEFAULT_CONTACT_TIMECONST
    noslip_iterations: int = DEFAULT_NOSLIP_ITERATIONS
    support: str = "table"

    def __post_init__(self):
        for name in _NON_NEGATIVE:
            value = _number(self, name)
            if not value >= 0:
                raise ConfigurationError(f"{name} must be a finite number >= 0, got {value!r}")
        for name in _POSITIVE:
            value = _number(self, name)
            if not value > 0:
                raise ConfigurationError(f"{name} must be a positive finite number, got {value!r}")
        ts = _number(self, "timestep")
        if not 0 < ts <= MAX_TIMESTEP:
            raise ConfigurationError(
                f"timestep must be in (0, {MAX_TIMESTEP:g}] seconds, got {self.timestep!r} "
                "(larger steps make the contact solver diverge)"
            )
        ce = self.control_every
        if isinstance(ce, bool) or not isinstance(ce, int) or ce < 1:
            raise ConfigurationError(f"control_every must be an integer >= 1, got {ce!r}")
        ns = self.noslip_iterations
        if isinstance(ns, bool) or not isinstance(ns, int) or ns < 0:
            raise ConfigurationError(f"noslip_iterations must be an integer >= 0, got {ns!r}")
        if self.decomposition not in DECOMPOSITIONS:
            raise ConfigurationError(
                f"decomposition must be one of {', '.join(map(repr, DECOMPOSITIONS))}, "
                f"got {self.decomposition!r}"
            )
        if self.support not in SUPPORTS:
            raise ConfigurationError(
                f"support must be one of {', '.join(map(repr, SUPPORTS))}, got {self.support!r}"
            )
        object.__setattr__(self, "shake_axis", _check_axis(self.shake_axis))
        object.__setattr__(self, "stop_early", bool(self.stop_early))
        object.__setattr__(self, "speed_limited", bool(self.speed_limited))

    def replace(self, **changes) -> ShakeConfig:
        """A copy with ``changes`` applied (validated); unknown names raise ``TypeError``."""
        unknown = sorted(set(changes) - set(field_names()))
        if unknown:
            raise TypeError(
                f"unknown shake setting(s) {', '.join(unknown)}; "
                f"ShakeConfig fields: {', '.join(field_names())}"
            )
        return dataclasses.replace(self, **changes) if changes else self

    def as_dict(self) -> dict:
        """The fields as a plain dict (JSON-friendly)."""
        out = dataclasses.asdict(self)
        if isinstance(out["shake_axis"], tuple):
            out["shake_axis"] = list(out["shake_axis"])
        return out


#: :class:`ShakeConfig` fields that define the compiled scene (the rest drive the trial).
SCENE_FIELDS = (
    "mu",
    "density",
    "timestep",
    "grip_force",
    "torsional",
    "decomposition",
    "contact_timeconst",
    "noslip_iterations",
    "support",
)


def field_names() -> tuple[str, ...]:
    """Names of the :class:`ShakeConfig` fields, in declaration order."""
    return tuple(f.name for f in dataclasses.fields(ShakeConfig))


def _number(cfg, name) -> float:
    value = getattr(cfg, name)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:  # numpy scalars
            value = float(value)
        except (TypeError, ValueError):
            raise ConfigurationError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise ConfigurationError(f"{name} must be finite, got {value!r}")
    return value


def _check_axis(axis):
    if isinstance(axis, str):
        if axis not in SHAKE_AXES:
            raise ConfigurationError(
                f"shake_axis must be one of {', '.join(map(repr, SHAKE_AXES))} or a (3,) "
                f"vector, got {axis!r}"
            )
        return axis
    try:
        values = tuple(float(v) for v in axis)
    except (TypeError, ValueError):
        raise ConfigurationError(
            f"shake_axis must be a name or a (3,) vector, got {axis!r}"
        ) from None
    norm = math.sqrt(sum(v * v for v in values)) if len(values) == 3 else 0.0
    if len(values) != 3 or not math.isfinite(norm) or norm < 1e-12:
        raise ConfigurationError(f"shake_axis must be a non-zero finite (3,) vector, got {axis!r}")
    return tuple(v / norm for v in values)
