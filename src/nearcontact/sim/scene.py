"""The shake test's MuJoCo scene, built with ``mujoco.MjSpec`` (hand + object + table).

:func:`build_scene` returns a :class:`ShakeScene`: the spec, the compiled
``mujoco.MjModel`` and the ids the trial needs (taken from the spec's elements after
compiling, not looked up by name).

Scene (world frame: ``+z`` up, the table top is the plane ``z = 0``)
--------------------------------------------------------------------
Object
    A free body. The object frame is kept upright (world ``z`` = object ``z``; cylinders and
    cones stand on their base) and the object is translated so its lowest vertex touches the
    table: the magnet "snap into place" of the paper is our exact initial pose
    (``T_world_object0``). Mass = mesh volume x ``density`` (default
    :data:`~nearcontact.sim.config.DEFAULT_DENSITY` = 400 kg/m^3, light wood / 3D-printed
    plastic; a 9 cm x 6 cm cylinder weighs 0.10 kg); the inertia tensor is the mesh's exact
    one for that density (given explicitly, not recomputed from the collision pieces).
Object collision geometry
    One convex hull when the object is convex, else convex pieces
    (:func:`~nearcontact.sim.decompose.decompose_convex`; ``decomposition`` forces
    ``"coacd"``, ``"vhacd"`` or ``"hull"``).
Hand
    The hand frame is posed at ``T_world_hand0 = T_world_object0 @ T_object_hand``. A free
    body ``hand_base`` (the hand frame) is welded to a mocap body ``hand_mocap`` whose pose
    the test drives (the arm): the weld gives the arm a stiff but soft-constraint
    compliance, and unlike a kinematic (mocap) parent it gives the fingers true velocities,
    so friction lifts the object. The links follow the hand's kinematic tree as nested
    bodies with ``hinge`` / ``slide`` joints (axis, limits and zero pose from the
    :class:`~nearcontact.hands.model.Joint`); joints with ``dof == -1`` and joints whose
    subtree carries no geometry are frozen at their value in ``q0``. Every hand body has
    gravity compensation (``gravcomp = 1``: the arm and the finger motors hold the hand's
    own weight), geoms get a density of :data:`HAND_DENSITY` for their inertia.
Hand collision geometry
    One convex hull per link mesh (MuJoCo would hull a non-convex link mesh anyway; the
    built-in hands are boxes and cylinders). Hand links do not collide with each other;
    they collide with the object and (``hand_table_collision=True``) the table.
Actuators and couplings
    One command per DOF. For a DOF *without* breakaway, one ``position`` actuator drives
    the *primary* joint of the DOF (its driven joint with the largest ``|multiplier|``),
    and every other joint of the DOF follows through an ``equality joint`` constraint
    ``value_j = (a_j / a_p) value_p + b_j - a_j b_p / a_p`` (a rigid mechanical coupling,
    GraspIt!'s rigid DOF: when one finger of the PR2 gripper touches first the other stops
    with it and the object is pushed; ``solref 0.005`` -- MuJoCo raises it to two steps,
    8 ms at the default 4 ms step -- with ``solimp 0.99 0.999`` keeps it stiff: the PR2
    gripper squeezes a 6 cm box by 2.5 mm in all at 4 ms, 4.2 mm with MuJoCo's default
    impedance). For a DOF *with* breakaway (Barrett fingers) every
    joint of the DOF gets its own position servo whose target follows the coupling of the
    common command ``target_j = a_j q_cmd + b_j``: when the proximal link is blocked the
    distal link keeps closing, which is what the Barrett's clutch does. Gains: each servo
    saturates at ``grip_force`` newtons at the fingertip (for a revolute joint the torque
    limit is ``grip_force`` times the lever arm from the joint axis to the farthest point of
    the joint's subtree; default 5 N, see :data:`~nearcontact.sim.config.DEFAULT_GRIP_FORCE`),
    ``kp`` is set so that the limit is reached ``SERVO_SATURATION`` (0.05 rad or 2 mm)
    behind the target, ``kv`` gives a 20 ms time constant. The trial keeps every target
    within ``SERVO_SATURATION`` of its joint (``ShakeConfig.speed_limited``,
    :meth:`ShakeScene.set_targets`): a blocked finger pushes at its limit, a released one
    does not spring ahead.
Contacts and solver
    Friction ``mu`` (the epsilon metric's, default 0.4) on every geom (MuJoCo takes the
    maximum of the pair), ``condim = 4``: sliding friction plus torsional friction
    ``torsional`` (default 0.002 m; a small contact patch: without it a two-point pinch
    lets the object spin freely about the line between the contacts, a real finger pad
    does not). Contact stiffness: ``solref = (contact_timeconst, 1)`` on every hand, object
    and table geom (default 8 ms, :data:`~nearcontact.sim.config.DEFAULT_CONTACT_TIMECONST`:
    at MuJoCo's 20 ms the fingers sank 8-15 mm into a 0.1 kg cylinder at 15 N). Elliptic
    friction cones with ``impratio = 10`` (MuJoCo's recommended setting against the
    creeping slip of soft contacts in grasping) and ``noslip_iterations`` (default 4) of
    MuJoCo's no-slip post-solve, the ``implicitfast`` integrator, Newton solver, ``timestep`` 4 ms by default (stable for these scenes, and
    the simulated closing stops where the kinematic closing does within the tests'
    tolerances, as at 2 ms; the 588 grasps of the Barrett paper set get the same success
    label at 2 ms and 4 ms but for 8 -- see ``benchmarks/physics.py`` for the step rate),
    gravity ``-9.81`` m/s^2.
Table
    A plane at ``z = 0`` with friction ``mu``; it collides with the object and the hand.
    With ``support="free"`` (:class:`~nearcontact.sim.config.ShakeConfig`) there is no
    table: the object body starts with gravity compensation (``gravcomp = 1``, it floats
    where it is) and the trial turns its weight on once the fingers have closed.

Numbers in the spec
    Every real number of the scene (poses, inertia, gains, mesh vertices, friction) is
    rounded to 9 significant digits before it enters the spec, the precision the scene's
    MJCF text had before it was built with ``MjSpec``: the compiled model, and so every
    trajectory and label, is bit-identical to the one of earlier versions (a 1e-9 relative
    change is physically nothing, but a chaotic 15 s shake can amplify it into a different
    outcome for a borderline grasp, and existing datasets would no longer reproduce).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from ..conventions import axis_angle_to_matrix, make_transform, matrix_to_quat
from ..errors import GraspError
from ._mujoco import import_mujoco
from .config import SCENE_FIELDS, ShakeConfig
from .decompose import decompose_convex
from .inputs import check_grasp_inputs

__all__ = ["HAND_DENSITY", "SERVO_DAMPING_TIME", "SERVO_SATURATION", "ShakeScene", "build_scene"]

log = logging.getLogger(__name__)

#: Density of the hand's links (kg/m^3), used only for their inertia.
HAND_DENSITY = 1000.0
#: Servo error at which the force limit is reached: revolute (rad), prismatic (m).
SERVO_SATURATION = (0.05, 0.002)
#: Servo damping time constant (s): kv = kp * SERVO_DAMPING_TIME.
SERVO_DAMPING_TIME = 0.02
#: Collision bits (contype, conaffinity): hand geoms touch the object (and the table),
#: object geoms the hand and the table; hand links never touch each other.
_HAND_BITS = (2, 1)
_OBJECT_BITS = (1, 2)
#: Joint equality (rigid coupling) softness.
_COUPLING_SOLREF = (0.005, 1.0)
_COUPLING_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
#: Arm weld softness.
_WELD_SOLREF = (0.01, 1.0)


def _r9(a) -> np.ndarray:
    """``a`` rounded to 9 significant digits (float64 array; see the module docstring)."""
    flat = np.ravel(np.asarray(a, dtype=np.float64))
    return np.array([float(f"{float(v):.9g}") for v in flat]).reshape(np.shape(a))


def _r9s(v) -> float:
    return float(f"{float(v):.9g}")


def _pose(T: np.ndarray) -> dict:
    """``pos`` / ``quat`` keyword arguments of an element placed at ``T`` (4, 4)."""
    return {"pos": _r9(T[:3, 3]), "quat": _r9(matrix_to_quat(T[:3, :3]))}


@dataclass
class ShakeScene:
    """A compiled shake-test scene.

    Attributes
    ----------
    spec : mujoco.MjSpec
        The editable model (``spec.to_xml()`` gives its MJCF text).
    model : mujoco.MjModel
    hand : HandModel
    object_mesh : trimesh.Trimesh
        Object frame, metres, COM at the origin.
    T_object_hand : (4, 4) float
        The grasp's hand pose in the object frame.
    q0 : (n_dof,) float
        The pre-grasp configuration (clipped into the limits).
    T_world_object0, T_world_hand0 : (4, 4) float
        Initial poses in the world (table top ``z = 0``).
    object_mass : float
        kg.
    mu : float
    decomposition : str
        ``"convex"``, ``"hull"``, ``"coacd"`` or ``"vhacd"``.
    n_object_pieces : int
    dof_command_range : (n_dof, 2) float
        Range the per-DOF command may take (DOF limits intersected with the range that
        keeps every rigidly coupled joint inside its own limits).
    dof_active : (n_dof,) bool
        DOFs that drive at least one simulated joint.
    joint_qpos : dict
        hand joint name -> qpos address of its MuJoCo joint (simulated joints only, in
        the order of the body tree).
    dof_joints : list of list of (joint name, multiplier, offset)
        Per DOF, its simulated joints.
    actuators : list of (actuator id, dof, multiplier, offset)
        Servo ``actuator id`` target = ``multiplier * q_cmd[dof] + offset``.
    object_body, hand_base_body, mocap_id, table_geom : int
        ``table_geom`` is -1 without a table.
    object_geoms, hand_geoms : (k,) int
    object_qpos, object_dof : int
        qpos / qvel address of the object's free joint, -1 for a fixed object.
    support : str
        ``"table"`` or ``"free"`` (the object floats, weightless until the trial's lift;
        :class:`~nearcontact.sim.config.ShakeConfig`).
    """

    spec: object
    model: object
    hand: object
    object_mesh: object
    T_object_hand: np.ndarray
    q0: np.ndarray
    T_world_object0: np.ndarray
    T_world_hand0: np.ndarray
    object_mass: float
    mu: float
    decomposition: str
    n_object_pieces: int
    dof_command_range: np.ndarray
    dof_active: np.ndarray
    joint_qpos: dict
    dof_joints: list
    actuators: list
    object_body: int
    hand_base_body: int
    mocap_id: int
    table_geom: int
    object_geoms: np.ndarray
    hand_geoms: np.ndarray
    object_qpos: int = field(default=-1)
    object_dof: int = field(default=-1)
    actuator_qpos: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    actuator_lead: np.ndarray = field(default_factory=lambda: np.zeros(0))
    support: str = "table"

    def set_object_weight(self, on: bool) -> None:
        """Turn gravity on the object on (``True``) or compensate it (``False``, MuJoCo
        ``body_gravcomp = 1``): the ``"free"`` support's object floats until the lift."""
        self.model.body_gravcomp[self.object_body] = 0.0 if on else 1.0

    @property
    def xml(self) -> str:
        """The scene as MJCF text (``spec.to_xml()``, meshes inlined)."""
        return self.spec.to_xml()

    def make_data(self):
        """A fresh ``mujoco.MjData`` at the initial state (hand at ``q0``, object on the table)."""
        mujoco = import_mujoco()
        d = mujoco.MjData(self.model)
        jv = self.hand.joint_values(self.q0)
        for name, adr in self.joint_qpos.items():
            d.qpos[adr] = jv[name]
        self.set_command(d, self.q0)
        mujoco.mj_forward(self.model, d)
        return d

    def set_command(self, d, q_cmd) -> None:
        """Set every servo's target from the per-DOF command ``q_cmd`` ``(n_dof,)``."""
        for act, dof, a, b in self.actuators:
            d.ctrl[act] = a * q_cmd[dof] + b

    def servo_targets(self, q_cmd) -> np.ndarray:
        """Each servo's target ``(n_servo,)`` for the per-DOF command ``q_cmd``."""
        return np.array([a * q_cmd[dof] + b for _, dof, a, b in self.actuators])

    def set_targets(self, d, targets, lead: bool = True) -> np.ndarray:
        """Set the servos' targets ``(n_servo,)``; returns what was set.

        ``lead=True`` first clips each target to within its :data:`SERVO_SATURATION`
        (``actuator_lead``) of its joint's current position: a blocked joint still
        pushes at its force limit, but a joint the object lets go of moves on only as
        fast as its command advances instead of springing toward a target far ahead (a
        worm-driven finger cannot outrun its motor).
        """
        t = np.asarray(targets, dtype=np.float64)
        if lead and len(t):
            q = d.qpos[self.actuator_qpos]
            t = np.clip(t, q - self.actuator_lead, q + self.actuator_lead)
        for k, (act, *_rest) in enumerate(self.actuators):
            d.ctrl[act] = t[k]
        return t

    def dof_values(self, d) -> np.ndarray:
        """Current DOF values ``(n_dof,)`` read back from each DOF's first simulated joint
        (``(value - offset) / multiplier``); ``q0`` for inactive DOFs."""
        q = np.array(self.q0, dtype=np.float64)
        for i, js in enumerate(self.dof_joints):
            if js:
                name, a, b = js[0]
                q[i] = (d.qpos[self.joint_qpos[name]] - b) / a
        return q


# --------------------------------------------------------------------------- spec parts
def _new_spec(mujoco, cfg: ShakeConfig):
    spec = mujoco.MjSpec()
    spec.modelname = "nearcontact_shake"
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    opt = spec.option
    opt.timestep = _r9s(cfg.timestep)
    opt.gravity = [0.0, 0.0, -9.81]
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    opt.impratio = 10.0
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    opt.iterations = 50
    opt.tolerance = 1e-8
    opt.noslip_iterations = int(cfg.noslip_iterations)
    spec.visual.global_.offwidth = 640
    spec.visual.global_.offheight = 480
    spec.worldbody.add_light(pos=[0.0, 0.0, 1.5], dir=[0.0, 0.0, -1.0])
    return spec


@dataclass(frozen=True)
class _Surface:
    """Contact settings shared by the hand's and the object's geoms."""

    condim: int
    friction: tuple
    solref: tuple

    @classmethod
    def of(cls, cfg: ShakeConfig) -> _Surface:
        return cls(
            condim=4 if cfg.torsional > 0 else 3,
            friction=(_r9s(cfg.mu), _r9s(cfg.torsional), 0.0001),
            solref=(_r9s(cfg.contact_timeconst), 1.0),
        )


def _add_object(spec, mesh, T_wo, density: float, free: bool):
    """The object body (free joint, explicit inertial). Returns ``(body, joint or None,
    mass)``; its geoms name the meshes ``obj_k`` that :func:`build_scene` adds after the
    hand's."""
    mass = float(abs(mesh.volume)) * density
    inertia = np.asarray(mesh.moment_inertia, dtype=np.float64) * density  # unit density
    com = np.asarray(mesh.center_mass, dtype=np.float64)
    body = spec.worldbody.add_body(name="object", **_pose(T_wo))
    joint = body.add_freejoint(name="object_free") if free else None
    body.explicitinertial = True
    body.ipos = _r9(com)
    body.mass = _r9s(mass)
    body.fullinertia = _r9(
        [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    )
    return body, joint, mass


def _add_object_geoms(mujoco, body, n_pieces: int, surface):
    geoms = []
    for k in range(n_pieces):
        geoms.append(
            body.add_geom(
                name=f"obj_{k}",
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=f"obj_{k}",
                contype=_OBJECT_BITS[0],
                conaffinity=_OBJECT_BITS[1],
                condim=surface.condim,
                friction=surface.friction,
                solref=surface.solref,
                group=2,
                rgba=[0.8, 0.5, 0.2, 1.0],
            )
        )
    return geoms


def _add_table(mujoco, spec, surface, hand_table_collision: bool):
    return spec.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[1.0, 1.0, 0.01],
        contype=1 if hand_table_collision else 0,
        conaffinity=1,
        condim=3,
        friction=[surface.friction[0], 0.005, 0.0001],
        solref=surface.solref,
        rgba=[0.6, 0.6, 0.6, 1.0],
    )


def _add_hand_base(spec, T_wh):
    mocap = spec.worldbody.add_body(name="hand_mocap", mocap=True, **_pose(T_wh))
    base = spec.worldbody.add_body(name="hand_base", gravcomp=1.0, **_pose(T_wh))
    base.add_freejoint(name="hand_free")
    base.explicitinertial = True
    base.ipos = [0.0, 0.0, 0.0]
    base.mass = 0.5
    base.inertia = [0.002, 0.002, 0.002]
    return mocap, base


def _motion(joint, value: float) -> np.ndarray:
    if joint.type == "revolute":
        return make_transform(axis_angle_to_matrix(joint.axis, value))
    if joint.type == "prismatic":
        return make_transform(None, np.asarray(joint.axis) * value)
    return np.eye(4)


class _HandTree:
    """Emits the hand's links as nested bodies under ``hand_base``.

    After :meth:`emit`: ``joints`` (hand joint name -> spec joint, simulated joints only),
    ``geoms`` (spec geoms in emission order) and ``simulated`` (names).
    """

    def __init__(self, mujoco, spec, hand, q0, surface):
        self.mujoco, self.spec, self.hand = mujoco, spec, hand
        self.surface = surface
        self.jv0 = hand.joint_values(q0)
        self.children: dict[str, list] = {}
        for j in hand.joints:
            self.children.setdefault(j.parent, []).append(j)
        self.mesh_of = {lk.name: lk.mesh for lk in hand.links}
        has_geo = self._subtree_has_geometry()
        self.simulated = {
            j.name
            for j in hand.joints
            if j.type != "fixed"
            and j.dof >= 0
            and has_geo.get(j.child, False)
            and j.multiplier != 0
        }
        self.joints: dict[str, object] = {}
        self.geoms: list = []
        self.n_bodies = 0

    def _has_mesh(self, link_name) -> bool:
        m = self.mesh_of.get(link_name)
        return m is not None and len(m.vertices) >= 4

    def _subtree_has_geometry(self) -> dict:
        """link name -> whether the link or any descendant has a mesh."""
        memo: dict[str, bool] = {}

        def visit(name):
            if name not in memo:
                kids = [visit(j.child) for j in self.children.get(name, [])]
                memo[name] = self._has_mesh(name) or any(kids)
            return memo[name]

        for lk in self.hand.links:
            visit(lk.name)
        return memo

    def emit(self, parent_body) -> None:
        self._emit_link(parent_body, self.hand.root_link, np.asarray(self.hand.T_hand_root), None)

    def _emit_link(self, parent_body, link_name, T_parent_body, joint) -> None:
        body = parent_body.add_body(
            name=f"link_{self.n_bodies}", gravcomp=1.0, **_pose(T_parent_body)
        )
        self.n_bodies += 1
        if not self._has_mesh(link_name):  # a tiny inertial keeps geometry-less bodies valid
            body.explicitinertial = True
            body.ipos = [0.0, 0.0, 0.0]
            body.mass = 0.001
            body.inertia = [1e-7, 1e-7, 1e-7]
        if joint is not None:
            self.joints[joint.name] = self._add_joint(body, joint)
        self._add_link_geom(body, link_name)
        for cj in self.children.get(link_name, []):
            if cj.name in self.simulated:
                self._emit_link(body, cj.child, cj.origin, cj)
            else:
                val = self.jv0[cj.name] if cj.type != "fixed" else 0.0
                self._emit_link(body, cj.child, cj.origin @ _motion(cj, val), None)

    def _add_joint(self, body, joint):
        J = self.mujoco.mjtJoint
        L = self.mujoco.mjtLimited
        lo, hi = joint.lower, joint.upper
        limited = bool(np.isfinite(lo) and np.isfinite(hi) and hi > lo)
        kw = {"range": [_r9s(lo), _r9s(hi)]} if limited else {}
        return body.add_joint(
            name=f"j_{joint.name}",
            type=J.mjJNT_HINGE if joint.type == "revolute" else J.mjJNT_SLIDE,
            axis=_r9(joint.axis),
            limited=L.mjLIMITED_TRUE if limited else L.mjLIMITED_FALSE,
            armature=0.0005,
            damping=0.01,
            **kw,
        )

    def _add_link_geom(self, body, link_name) -> None:
        if not self._has_mesh(link_name):
            return
        try:
            hull = self.mesh_of[link_name].convex_hull
        except Exception as exc:
            log.warning(
                "hand link '%s': no convex hull (%s); it has no collision geometry", link_name, exc
            )
            return
        if hull.volume <= 1e-12:
            log.warning("hand link '%s': flat convex hull; it has no collision geometry", link_name)
            return
        name = f"hand_{len(self.geoms)}"
        self.spec.add_mesh(name=name, uservert=_r9(hull.vertices).ravel())
        self.geoms.append(
            body.add_geom(
                name=name,
                type=self.mujoco.mjtGeom.mjGEOM_MESH,
                meshname=name,
                contype=_HAND_BITS[0],
                conaffinity=_HAND_BITS[1],
                condim=self.surface.condim,
                friction=self.surface.friction,
                solref=self.surface.solref,
                density=HAND_DENSITY,
                group=1,
            )
        )


# --------------------------------------------------------------------------- drives
@dataclass
class _Drives:
    """Per-DOF simulated joints, command ranges and servos (before compiling)."""

    dof_joints: list  # per DOF: [(joint name, a, b, Joint)]
    cmd_range: np.ndarray
    servos: list = field(default_factory=list)  # (spec actuator, dof, a, b)


def _lever_arm(joint, fk0, link_idx, subtree_points) -> float:
    """Revolute joint: largest distance of its subtree from its axis (m; 5 cm without
    geometry); prismatic: 0."""
    if joint.type != "revolute":
        return 0.0
    pts = subtree_points(joint.child)
    if not pts:
        return 0.05
    sub = np.concatenate(pts)
    T_j = fk0[link_idx[joint.child]]
    axis_w = T_j[:3, :3] @ joint.axis
    rel = sub - T_j[:3, 3]
    return float(np.linalg.norm(rel - np.outer(rel @ axis_w, axis_w), axis=1).max())


class _SubtreePoints:
    """link -> its subtree's mesh vertices in the hand frame at ``q0`` (lever arms)."""

    def __init__(self, hand, fk0, link_idx, children):
        self.children = children
        self.pts = {}
        for lk in hand.links:
            if lk.mesh is not None and len(lk.mesh.vertices):
                T = fk0[link_idx[lk.name]]
                self.pts[lk.name] = np.asarray(lk.mesh.vertices) @ T[:3, :3].T + T[:3, 3]

    def __call__(self, name) -> list:
        out = [self.pts[name]] if name in self.pts else []
        for j in self.children.get(name, []):
            out += self(j.child)
        return out


def _coupled_range(js, lo, hi):
    """Command range that keeps every rigidly coupled joint ``js`` inside its limits."""
    for _, a, b, j in js:
        if np.isfinite(j.lower) and np.isfinite(j.upper):
            v = sorted(((j.lower - b) / a, (j.upper - b) / a))
            lo, hi = max(lo, v[0]), min(hi, v[1])
    return lo, hi


def _add_servo(mujoco, spec, joint_name, joint, lever, grip_force):
    if joint.type == "revolute":
        fmax = grip_force * max(lever, 0.01)
        kp = fmax / SERVO_SATURATION[0]
    else:
        fmax = grip_force
        kp = fmax / SERVO_SATURATION[1]
    kv = kp * SERVO_DAMPING_TIME
    L = mujoco.mjtLimited
    act = spec.add_actuator(
        name=f"act_{len(spec.actuators)}",
        target=f"j_{joint_name}",
        trntype=mujoco.mjtTrn.mjTRN_JOINT,
    )
    act.set_to_position(kp=_r9s(kp), kv=_r9s(kv))  # MJCF <position kp kv> (mujoco >= 3.3.3)
    act.forcerange = [_r9s(-fmax), _r9s(fmax)]
    act.forcelimited = L.mjLIMITED_TRUE
    act.ctrllimited = L.mjLIMITED_FALSE
    return act


def _add_coupling(mujoco, spec, follower, primary) -> None:
    """Rigid coupling: joint ``follower`` = c0 + c1 * joint ``primary`` (name, a, b)."""
    (name, a, b), (pname, pa, pb) = follower, primary
    c1 = a / pa
    c0 = b - a * pb / pa
    eq = spec.add_equality(
        type=mujoco.mjtEq.mjEQ_JOINT,
        name1=f"j_{name}",
        name2=f"j_{pname}",
        solref=_COUPLING_SOLREF,
        solimp=_COUPLING_SOLIMP,
    )
    data = np.array(eq.data, dtype=np.float64)
    data[:5] = [_r9s(c0), _r9s(c1), 0.0, 0.0, 0.0]  # polynomial coefficients c0..c4
    eq.data = data


def _add_drives(mujoco, spec, hand, tree: _HandTree, q0, grip_force) -> _Drives:
    """Servos and rigid couplings of every DOF (see the module docstring)."""
    n_dof = hand.n_dof
    drives = _Drives([[] for _ in range(n_dof)], np.array(hand.dof_limits, dtype=np.float64))
    for j in hand.joints:
        if j.name in tree.simulated:
            drives.dof_joints[j.dof].append((j.name, j.multiplier, j.offset, j))
    fk0 = hand.forward_kinematics(q0)[0]
    link_idx = {n: i for i, n in enumerate(hand.link_names)}
    subtree_points = _SubtreePoints(hand, fk0, link_idx, tree.children)
    brk = np.asarray(hand.breakaway, dtype=bool)
    for i in range(n_dof):
        js = sorted(drives.dof_joints[i], key=lambda t: -abs(t[1]))
        if not js:
            continue
        if not brk[i]:
            lo, hi = _coupled_range(js, *drives.cmd_range[i])
            if lo <= hi:
                drives.cmd_range[i] = (lo, hi)
        for name, a, b, j in js if brk[i] else js[:1]:
            lever = _lever_arm(j, fk0, link_idx, subtree_points)
            drives.servos.append((_add_servo(mujoco, spec, name, j, lever, grip_force), i, a, b))
        if not brk[i]:
            for name, a, b, _ in js[1:]:
                _add_coupling(mujoco, spec, (name, a, b), js[0][:3])
    return drives


# --------------------------------------------------------------------------- build
def scene_config(config: ShakeConfig | None, overrides: dict) -> ShakeConfig:
    """``config`` (default :class:`ShakeConfig`) with scene-setting ``overrides`` applied."""
    cfg = ShakeConfig() if config is None else config
    bad = sorted(set(overrides) - set(SCENE_FIELDS))
    if bad:
        raise TypeError(
            f"build_scene() got unexpected keyword(s) {', '.join(bad)}; scene settings: "
            f"{', '.join(SCENE_FIELDS)}"
        )
    return cfg.replace(**overrides)


def build_scene(
    hand,
    obj,
    T_object_hand,
    q0=None,
    config: ShakeConfig | None = None,
    *,
    table: bool | None = None,
    hand_table_collision: bool = True,
    free_object: bool = True,
    **overrides,
) -> ShakeScene:
    """Build and compile the MuJoCo scene for one grasp (see the module docstring).

    Parameters
    ----------
    hand : HandModel
    obj : trimesh.Trimesh, PreparedObject, str or path
        Object mesh (object frame, metres, COM at the origin, as from
        :func:`nearcontact.load_object`), a prepared object (its mesh) or an object
        name / mesh path for ``load_object``.
    T_object_hand : (4, 4) float
        Hand pose in the object frame (pre-grasp).
    q0 : (n_dof,) float, optional
        Pre-grasp configuration; default ``hand.open_configuration()``.
    config : ShakeConfig, optional
        Its scene fields (:data:`~nearcontact.sim.config.SCENE_FIELDS`: ``mu``,
        ``density``, ``timestep``, ``grip_force``, ``torsional``, ``decomposition``) are
        used; default ``ShakeConfig()``.
    table : bool, optional
        Add the table plane at ``z = 0`` (default: when ``config.support`` is
        ``"table"``).
    hand_table_collision : bool
        Whether the hand's links collide with the table.
    free_object : bool
        ``False`` fixes the object in place (no free joint): used to compare the simulated
        closing with the kinematic one.
    **overrides
        Scene fields overriding ``config`` (``mu=0.5``, ``density=1000.0``, ...).

    Raises
    ------
    GraspError, ConfigurationError
        Bad hand, object, pose or configuration; invalid physical parameters.
    """
    cfg = scene_config(config, overrides)
    obj, T_oh, q0 = check_grasp_inputs(hand, obj, T_object_hand, q0)
    mujoco = import_mujoco()
    verts = np.asarray(obj.vertices, dtype=np.float64)
    T_wo = make_transform(None, [0.0, 0.0, -float(verts[:, 2].min())])
    T_wh = T_wo @ T_oh
    pieces, method = decompose_convex(obj, cfg.decomposition)

    # element order (meshes: hand then object; bodies: object, mocap, hand) is part of
    # the model: it fixes ids, the contact order and so the solver's floating point sums
    spec = _new_spec(mujoco, cfg)
    surface = _Surface.of(cfg)
    if table is None:
        table = cfg.support == "table"
    table_geom = _add_table(mujoco, spec, surface, hand_table_collision) if table else None
    obj_body, obj_joint, mass = _add_object(spec, obj, T_wo, cfg.density, free_object)
    if cfg.support == "free":
        obj_body.gravcomp = 1.0  # weightless until the trial's lift
    obj_geoms = _add_object_geoms(mujoco, obj_body, len(pieces), surface)
    mocap, base = _add_hand_base(spec, T_wh)
    tree = _HandTree(mujoco, spec, hand, q0, surface)
    tree.emit(base)
    for k, p in enumerate(pieces):
        spec.add_mesh(name=f"obj_{k}", uservert=_r9(p.vertices).ravel())
    weld = spec.add_equality(
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1="hand_mocap",
        name2="hand_base",
        solref=_WELD_SOLREF,
    )
    weld.data[:3] = [0.0, 0.0, 0.0]  # anchor: the hand frame origin
    drives = _add_drives(mujoco, spec, hand, tree, q0, cfg.grip_force)
    try:
        model = spec.compile()
    except Exception as exc:
        raise GraspError(
            f"MuJoCo could not compile the shake scene for hand '{hand.name}': {exc}"
        ) from exc

    return ShakeScene(
        spec=spec,
        model=model,
        hand=hand,
        object_mesh=obj,
        T_object_hand=T_oh,
        q0=q0,
        T_world_object0=T_wo,
        T_world_hand0=T_wh,
        object_mass=mass,
        mu=float(cfg.mu),
        decomposition=method,
        n_object_pieces=len(pieces),
        dof_command_range=drives.cmd_range,
        dof_active=np.array([bool(js) for js in drives.dof_joints]),
        joint_qpos={n: int(model.jnt_qposadr[j.id]) for n, j in tree.joints.items()},
        dof_joints=[[(n, a, b) for n, a, b, _ in js] for js in drives.dof_joints],
        actuators=[(act.id, i, a, b) for act, i, a, b in drives.servos],
        object_body=obj_body.id,
        hand_base_body=base.id,
        mocap_id=int(model.body_mocapid[mocap.id]),
        table_geom=table_geom.id if table_geom is not None else -1,
        object_geoms=np.array([g.id for g in obj_geoms], dtype=int),
        hand_geoms=np.array([g.id for g in tree.geoms], dtype=int),
        object_qpos=int(model.jnt_qposadr[obj_joint.id]) if obj_joint is not None else -1,
        object_dof=int(model.jnt_dofadr[obj_joint.id]) if obj_joint is not None else -1,
        actuator_qpos=np.array(
            [model.jnt_qposadr[model.actuator_trnid[act.id, 0]] for act, *_ in drives.servos],
            dtype=int,
        ),
        actuator_lead=np.array(
            [
                SERVO_SATURATION[0 if model.jnt_type[model.actuator_trnid[act.id, 0]] == 3 else 1]
                for act, *_ in drives.servos
            ]
        ),
        support=cfg.support,
    )
