"""Physics shake test in MuJoCo: a simulated grasp-success label (paper IV-B.1).

The paper labels each grasp by executing it on a WAM arm with a Barrett hand: close the
fingers, lift the object, rotate the wrist back and forth for 15 s; the grasp succeeds when
the object is still held. This module rebuilds that test in MuJoCo (``pip install
'nearcontact[mujoco]'``), headless, deterministic, from any :class:`HandModel` and any
object mesh.

Two public functions:

* :func:`build_scene` -- the MJCF model (hand + object + table), returned as a
  :class:`ShakeScene` (the XML text, the compiled ``mujoco.MjModel`` and the index maps).
* :func:`shake_test` -- one trial: settle, close, lift, shake, judge -> :class:`ShakeResult`.

Scene (world frame: ``+z`` up, the table top is the plane ``z = 0``)
--------------------------------------------------------------------
Object
    A free body. The object frame is kept upright (world ``z`` = object ``z``; cylinders and
    cones stand on their base) and the object is translated so its lowest vertex touches the
    table: the magnet "snap into place" of the paper is our exact initial pose
    (``T_world_object0``). Mass = mesh volume x ``density`` (default
    :data:`DEFAULT_DENSITY` = 400 kg/m^3, light wood / 3D-printed plastic; a 9 cm x 6 cm
    cylinder weighs 0.10 kg); the inertia tensor is the mesh's exact one for that density
    (given explicitly, not recomputed from the collision pieces).
Object collision geometry
    MuJoCo collides meshes through their convex hulls, so a convex object is one hull. A
    non-convex object (mesh volume < ``(1 - CONVEXITY_TOLERANCE)`` x hull volume) is
    decomposed into convex pieces: with CoACD (``pip install coacd``; it cuts the mesh
    itself instead of voxelising it, so the pieces follow the surface; concavity threshold
    0.05, a reduced tree search of 60 iterations / depth 2 for speed, seed 0) when it is
    installed, otherwise with V-HACD through trimesh (``vhacdx``). ``decomposition=`` forces ``"coacd"``, ``"vhacd"`` or
    ``"hull"`` (a single hull, ignoring concavities). Decompositions are cached per mesh.
    Every primitive of the shape library is convex, so decomposition only runs for
    user meshes.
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
    the joint's subtree), ``kp`` is set so that the limit is reached ``SERVO_SATURATION``
    (0.05 rad or 2 mm) behind the target, ``kv`` gives a 20 ms time constant.
Contacts and solver
    Friction ``mu`` (the epsilon metric's, default 0.4) on every geom (MuJoCo takes the
    maximum of the pair), ``condim = 4``: sliding friction plus torsional friction
    ``torsional`` (default 0.002 m; a small contact patch: without it a two-point pinch
    lets the object spin freely about the line between the contacts, a real finger pad
    does not). Elliptic friction cones with ``impratio = 10`` (MuJoCo's recommended setting
    against the creeping slip of soft contacts in grasping), the ``implicitfast``
    integrator, Newton solver, ``timestep`` 4 ms by default (:data:`DEFAULT_TIMESTEP`;
    stable for these scenes, and the simulated closing stops where the kinematic closing
    does within the tests' tolerances, as at 2 ms; the 588 grasps of the Barrett paper
    set get the same success label at 2 ms and 4 ms but for 8 -- see
    ``benchmarks/physics.py`` for the step rate), gravity ``-9.81`` m/s^2.
Table
    A plane at ``z = 0`` with friction ``mu``; it collides with the object and the hand.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..conventions import as_transforms, make_transform
from ..errors import ConfigurationError, GraspError, InputShapeError, require_extra

__all__ = [
    "DEFAULT_DENSITY",
    "DEFAULT_TIMESTEP",
    "ShakeScene",
    "ShakeResult",
    "build_scene",
    "shake_test",
    "decompose_convex",
    "is_convex",
]

#: Default object density (kg/m^3): light wood / 3D-printed plastic.
DEFAULT_DENSITY = 400.0
#: Default physics step (s): 4 ms (a 15 s Barrett trial in ~0.4 s of CPU, half of 2 ms).
DEFAULT_TIMESTEP = 0.004
#: Density of the hand's links (kg/m^3), used only for their inertia.
HAND_DENSITY = 1000.0
#: A mesh is convex when its volume is at least (1 - this) x its hull's volume.
CONVEXITY_TOLERANCE = 1e-3
#: Servo error at which the force limit is reached: revolute (rad), prismatic (m).
SERVO_SATURATION = (0.05, 0.002)
#: Servo damping time constant (s): kv = kp * SERVO_DAMPING_TIME.
SERVO_DAMPING_TIME = 0.02

_DECOMP_CACHE: dict[tuple, list] = {}


# --------------------------------------------------------------------------- helpers
def _mujoco():
    return require_extra("mujoco", "mujoco")


def _quat(R: np.ndarray) -> np.ndarray:
    """(w, x, y, z) unit quaternion of a rotation matrix (3, 3)."""
    R = np.asarray(R, dtype=np.float64)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def _quat_to_matrix(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _fmt(a) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.ravel(a))


def _pose_attr(T: np.ndarray) -> str:
    return f'pos="{_fmt(T[:3, 3])}" quat="{_fmt(_quat(T[:3, :3]))}"'


def _mesh_key(mesh) -> tuple:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return (h.hexdigest(),)


def is_convex(mesh, tolerance: float = CONVEXITY_TOLERANCE) -> bool:
    """Whether ``mesh`` (watertight) is convex: volume >= (1 - tolerance) x hull volume."""
    hull_volume = float(mesh.convex_hull.volume)
    if hull_volume <= 0:
        return True
    return float(abs(mesh.volume)) >= (1.0 - tolerance) * hull_volume


def decompose_convex(mesh, method: str = "auto", *, max_pieces: int = 32) -> tuple[list, str]:
    """Convex pieces of ``mesh`` for collision: ``(pieces, method_used)``.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Watertight object mesh, metres, object frame.
    method : {"auto", "coacd", "vhacd", "hull"}
        ``"auto"``: one hull when the mesh is convex (:func:`is_convex`), else CoACD when
        installed, else V-HACD. ``"hull"`` always gives the single convex hull.
    max_pieces : int
        Upper bound on the number of pieces (CoACD ``max_convex_hull``, V-HACD
        ``maxConvexHulls``).

    Returns
    -------
    pieces : list of trimesh.Trimesh
        Convex hulls in the object frame.
    method_used : str
        ``"convex"`` (the mesh was convex), ``"hull"``, ``"coacd"`` or ``"vhacd"``.
    """
    if method not in ("auto", "coacd", "vhacd", "hull"):
        raise ConfigurationError(
            f"decomposition must be 'auto', 'coacd', 'vhacd' or 'hull', got {method!r}"
        )
    if method == "hull":
        return [mesh.convex_hull], "hull"
    if method == "auto":
        if is_convex(mesh):
            return [mesh.convex_hull], "convex"
        try:
            import coacd  # noqa: F401

            method = "coacd"
        except ImportError:
            method = "vhacd"
    key = _mesh_key(mesh) + (method, int(max_pieces))
    if key in _DECOMP_CACHE:
        return [p.copy() for p in _DECOMP_CACHE[key]], method
    import trimesh

    if method == "coacd":
        coacd = require_extra("coacd", "all")
        try:
            coacd.set_log_level("error")
        except Exception:  # pragma: no cover - older coacd
            pass
        parts = coacd.run_coacd(
            coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
            threshold=0.05,
            max_convex_hull=int(max_pieces),
            preprocess_mode="off",  # load_object meshes are already watertight manifolds
            mcts_iterations=60,
            mcts_max_depth=2,
            seed=0,
        )
        pieces = [trimesh.Trimesh(v, f, process=True).convex_hull for v, f in parts]
    else:
        try:
            parts = trimesh.decomposition.convex_decomposition(mesh, maxConvexHulls=int(max_pieces))
        except Exception as exc:
            raise GraspError(f"V-HACD decomposition failed: {exc}") from exc
        if isinstance(parts, dict):
            parts = [parts]
        pieces = []
        for p in parts:
            if isinstance(p, dict):
                p = trimesh.Trimesh(**p)
            pieces.append(p.convex_hull)
    pieces = [p for p in pieces if len(p.vertices) >= 4 and p.volume > 1e-12]
    if not pieces:
        raise GraspError(f"{method} decomposition produced no usable convex piece")
    _DECOMP_CACHE[key] = [p.copy() for p in pieces]
    return pieces, method


# --------------------------------------------------------------------------- scene
@dataclass
class ShakeScene:
    """A compiled shake-test scene.

    Attributes
    ----------
    xml : str
        The MJCF text (self-contained: meshes inlined as vertex lists).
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
        hand joint name -> qpos address of its MuJoCo joint (simulated joints only).
    dof_joints : list of list of (joint name, multiplier, offset)
        Per DOF, its simulated joints.
    actuators : list of (actuator id, dof, multiplier, offset)
        Servo ``actuator id`` target = ``multiplier * q_cmd[dof] + offset``.
    object_body, hand_base_body, mocap_id, table_geom : int
    object_geoms, hand_geoms : (k,) int
    """

    xml: str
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
    object_qpos: int = field(default=0)

    def make_data(self):
        """A fresh ``mujoco.MjData`` at the initial state (hand at ``q0``, object on the table)."""
        mujoco = _mujoco()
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

    def dof_values(self, d) -> np.ndarray:
        """Current DOF values ``(n_dof,)`` read back from each DOF's first simulated joint
        (``(value - offset) / multiplier``); ``q0`` for inactive DOFs."""
        q = np.array(self.q0, dtype=np.float64)
        for i, js in enumerate(self.dof_joints):
            if js:
                name, a, b = js[0]
                q[i] = (d.qpos[self.joint_qpos[name]] - b) / a
        return q


def _subtree_has_geometry(hand) -> dict:
    """link name -> whether the link or any descendant has a mesh."""
    children: dict[str, list[str]] = {}
    for j in hand.joints:
        children.setdefault(j.parent, []).append(j.child)
    mesh_of = {lk.name: lk.mesh for lk in hand.links}
    memo: dict[str, bool] = {}

    def rec(name):
        if name not in memo:
            m = mesh_of.get(name)
            own = m is not None and len(m.vertices) >= 4
            memo[name] = own or any(rec(c) for c in children.get(name, []))
        return memo[name]

    for lk in hand.links:
        rec(lk.name)
    return memo


def _motion(joint, value: float) -> np.ndarray:
    from ..conventions import axis_angle_to_matrix

    if joint.type == "revolute":
        return make_transform(axis_angle_to_matrix(joint.axis, value))
    if joint.type == "prismatic":
        return make_transform(None, np.asarray(joint.axis) * value)
    return np.eye(4)


def _check_inputs(hand, obj, T_object_hand, q0):
    from ..hands.model import HandModel

    if not isinstance(hand, HandModel):
        raise GraspError(f"hand must be a HandModel, got {type(hand).__name__}")
    import trimesh

    if isinstance(obj, str):
        from ..geometry.mesh import load_object

        obj = load_object(obj)
    if not isinstance(obj, trimesh.Trimesh):
        raise GraspError(
            f"obj must be a trimesh.Trimesh or an object name, got {type(obj).__name__}"
        )
    try:
        T = as_transforms(T_object_hand, "T_object_hand")
    except InputShapeError as exc:
        raise ConfigurationError(str(exc)) from None
    if T.shape[0] != 1:
        raise ConfigurationError(
            f"T_object_hand must be one (4, 4) pose, got {np.shape(T_object_hand)}"
        )
    if q0 is None:
        q0 = hand.open_configuration()
    q = np.asarray(q0, dtype=np.float64)
    if q.shape != (hand.n_dof,) or not np.all(np.isfinite(q)):
        raise ConfigurationError(
            f"q0 for hand '{hand.name}' must be finite with shape ({hand.n_dof},) "
            f"(DOFs: {', '.join(hand.dof_names)}), got shape {q.shape}"
        )
    q = np.clip(q, hand.dof_limits[:, 0], hand.dof_limits[:, 1])
    return obj, T[0], q


def build_scene(
    hand,
    obj,
    T_object_hand,
    q0=None,
    *,
    mu: float = 0.4,
    density: float = DEFAULT_DENSITY,
    table: bool = True,
    timestep: float = DEFAULT_TIMESTEP,
    grip_force: float = 15.0,
    torsional: float = 0.002,
    decomposition: str = "auto",
    hand_table_collision: bool = True,
    free_object: bool = True,
) -> ShakeScene:
    """Assemble and compile the MJCF scene for one grasp (see the module docstring).

    Parameters
    ----------
    hand : HandModel
    obj : trimesh.Trimesh or str
        Object mesh (object frame, metres, COM at the origin, as from
        :func:`nearcontact.load_object`) or an object name for ``load_object``.
    T_object_hand : (4, 4) float
        Hand pose in the object frame (pre-grasp).
    q0 : (n_dof,) float, optional
        Pre-grasp configuration; default ``hand.open_configuration()``.
    mu : float
        Coulomb friction coefficient (the epsilon metric's ``mu``).
    density : float
        Object density, kg/m^3.
    table : bool
        Add the table plane at ``z = 0``.
    timestep : float
        Seconds.
    grip_force : float
        Force limit of each servo at the fingertip, newtons (see the module docstring).
    torsional : float
        Torsional friction coefficient (metres, MuJoCo ``condim = 4``); 0 gives ``condim 3``.
    decomposition : {"auto", "coacd", "vhacd", "hull"}
        Object collision geometry (see :func:`decompose_convex`).
    hand_table_collision : bool
        Whether the hand's links collide with the table.
    free_object : bool
        ``False`` fixes the object in place (no free joint): used to compare the simulated
        closing with the kinematic one.

    Raises
    ------
    GraspError, ConfigurationError
        Bad hand, object, pose or configuration; invalid physical parameters.
    """
    mujoco = _mujoco()
    obj, T_oh, q0 = _check_inputs(hand, obj, T_object_hand, q0)
    for name, value in (
        ("mu", mu),
        ("density", density),
        ("timestep", timestep),
        ("grip_force", grip_force),
    ):
        if not (np.isfinite(value) and value > 0):
            raise ConfigurationError(f"{name} must be a positive finite number, got {value!r}")
    if not (np.isfinite(torsional) and torsional >= 0):
        raise ConfigurationError(f"torsional must be >= 0, got {torsional!r}")

    # ---- object placement: upright, lowest point on the table -----------------------
    verts = np.asarray(obj.vertices, dtype=np.float64)
    T_wo = make_transform(None, [0.0, 0.0, -float(verts[:, 2].min())])
    T_wh = T_wo @ T_oh
    pieces, method = decompose_convex(obj, decomposition)
    volume = float(abs(obj.volume))
    mass = volume * density
    inertia = np.asarray(obj.moment_inertia, dtype=np.float64) * density  # unit density -> density
    com = np.asarray(obj.center_mass, dtype=np.float64)

    # ---- hand tree ----------------------------------------------------------------
    has_geo = _subtree_has_geometry(hand)
    jv0 = hand.joint_values(q0)
    joints_by_parent: dict[str, list] = {}
    for j in hand.joints:
        joints_by_parent.setdefault(j.parent, []).append(j)
    mesh_of = {lk.name: lk.mesh for lk in hand.links}
    simulated = {
        j.name
        for j in hand.joints
        if j.type != "fixed" and j.dof >= 0 and has_geo.get(j.child, False) and j.multiplier != 0
    }
    # link -> subtree points in the link frame (lever arms)
    fk0 = hand.forward_kinematics(q0)[0]
    link_idx = {n: i for i, n in enumerate(hand.link_names)}
    pts_hand = {}
    for lk in hand.links:
        if lk.mesh is not None and len(lk.mesh.vertices):
            T = fk0[link_idx[lk.name]]
            pts_hand[lk.name] = np.asarray(lk.mesh.vertices) @ T[:3, :3].T + T[:3, 3]

    def subtree_points(name):
        out = [pts_hand[name]] if name in pts_hand else []
        for j in joints_by_parent.get(name, []):
            out += subtree_points(j.child)
        return out

    assets: list[str] = []
    body_xml: list[str] = []
    hand_geom_names: list[str] = []
    hand_ct, hand_ca = 2, 1
    table_ct, table_ca = (1, 1) if hand_table_collision else (0, 1)
    cond = 4 if torsional > 0 else 3
    fr = f"{mu:.9g} {torsional:.9g} 0.0001"

    def geoms_for(link_name, indent):
        m = mesh_of.get(link_name)
        if m is None or len(m.vertices) < 4:
            return
        try:
            hull = m.convex_hull
        except Exception:
            return
        if hull.volume <= 1e-12:
            return
        gname = f"hand_{len(hand_geom_names)}"
        assets.append(f'<mesh name="{gname}" vertex="{_fmt(hull.vertices)}"/>')
        body_xml.append(
            f'{indent}<geom name="{gname}" type="mesh" mesh="{gname}" contype="{hand_ct}" '
            f'conaffinity="{hand_ca}" condim="{cond}" friction="{fr}" density="{HAND_DENSITY}" '
            f'group="1"/>'
        )
        hand_geom_names.append(gname)

    body_names = {}

    def emit_link(link_name, T_parent_body, depth, joint=None):
        indent = "  " * (depth + 3)
        bname = f"link_{len(body_names)}"
        body_names[link_name] = bname
        body_xml.append(f'{indent}<body name="{bname}" {_pose_attr(T_parent_body)} gravcomp="1">')
        # an explicit tiny inertial keeps geometry-less moving bodies valid
        m = mesh_of.get(link_name)
        if m is None or len(m.vertices) < 4:
            body_xml.append(
                f'{indent}  <inertial pos="0 0 0" mass="0.001" diaginertia="1e-7 1e-7 1e-7"/>'
            )
        if joint is not None:
            lo, hi = joint.lower, joint.upper
            jtype = "hinge" if joint.type == "revolute" else "slide"
            limited = np.isfinite(lo) and np.isfinite(hi) and hi > lo
            rng = f'range="{lo:.9g} {hi:.9g}" limited="true"' if limited else 'limited="false"'
            body_xml.append(
                f'{indent}  <joint name="j_{joint.name}" type="{jtype}" axis="{_fmt(joint.axis)}" '
                f'{rng} armature="0.0005" damping="0.01"/>'
            )
        geoms_for(link_name, indent + "  ")
        for cj in joints_by_parent.get(link_name, []):
            if cj.name in simulated:
                emit_link(cj.child, cj.origin, depth + 1, cj)
            else:
                val = jv0[cj.name] if cj.type != "fixed" else 0.0
                emit_link(cj.child, cj.origin @ _motion(cj, val), depth + 1, None)
        body_xml.append(f"{indent}</body>")

    emit_link(hand.root_link, np.asarray(hand.T_hand_root), 0, None)

    # ---- couplings / actuators ----------------------------------------------------
    n_dof = hand.n_dof
    dof_joints: list[list] = [[] for _ in range(n_dof)]
    for j in hand.joints:
        if j.name in simulated:
            dof_joints[j.dof].append((j.name, j.multiplier, j.offset, j))
    cmd_range = np.array(hand.dof_limits, dtype=np.float64)
    equalities: list[str] = []
    actuator_xml: list[str] = []
    actuator_map: list[tuple] = []  # (actuator name, dof, a, b)
    brk = np.asarray(hand.breakaway, dtype=bool)
    for i in range(n_dof):
        js = sorted(dof_joints[i], key=lambda t: -abs(t[1]))
        if not js:
            continue
        lo, hi = cmd_range[i]
        if not brk[i]:
            for _, a, b, j in js:  # keep every rigidly coupled joint inside its limits
                if np.isfinite(j.lower) and np.isfinite(j.upper):
                    v = sorted(((j.lower - b) / a, (j.upper - b) / a))
                    lo, hi = max(lo, v[0]), min(hi, v[1])
            if lo <= hi:
                cmd_range[i] = (lo, hi)
        primaries = js[:1] if not brk[i] else js
        for name, a, b, j in primaries:
            sub = np.concatenate(subtree_points(j.child)) if subtree_points(j.child) else None
            T_j = fk0[link_idx[j.child]]
            if j.type == "revolute":
                if sub is not None:
                    axis_w = T_j[:3, :3] @ j.axis
                    rel = sub - T_j[:3, 3]
                    lever = np.linalg.norm(rel - np.outer(rel @ axis_w, axis_w), axis=1).max()
                else:
                    lever = 0.05
                lever = max(float(lever), 0.01)
                fmax = grip_force * lever
                kp = fmax / SERVO_SATURATION[0]
            else:
                fmax = grip_force
                kp = fmax / SERVO_SATURATION[1]
            kv = kp * SERVO_DAMPING_TIME
            aname = f"act_{len(actuator_map)}"
            actuator_xml.append(
                f'<position name="{aname}" joint="j_{name}" kp="{kp:.9g}" kv="{kv:.9g}" '
                f'forcerange="{-fmax:.9g} {fmax:.9g}" forcelimited="true" ctrllimited="false"/>'
            )
            actuator_map.append((aname, i, a, b))
        if not brk[i]:
            pname, pa, pb, _ = js[0]
            for name, a, b, _ in js[1:]:
                c1 = a / pa
                c0 = b - a * pb / pa
                equalities.append(
                    f'<joint joint1="j_{name}" joint2="j_{pname}" polycoef="{c0:.9g} {c1:.9g} 0 0 0" '
                    f'solref="0.005 1" solimp="0.99 0.999 0.001"/>'
                )

    # ---- object ---------------------------------------------------------------------
    obj_assets, obj_geoms = [], []
    for k, p in enumerate(pieces):
        obj_assets.append(f'<mesh name="obj_{k}" vertex="{_fmt(p.vertices)}"/>')
        obj_geoms.append(
            f'<geom name="obj_{k}" type="mesh" mesh="obj_{k}" contype="1" conaffinity="2" '
            f'condim="{cond}" friction="{fr}" group="2" rgba="0.8 0.5 0.2 1"/>'
        )
    In = inertia
    full = (
        f"{In[0, 0]:.9g} {In[1, 1]:.9g} {In[2, 2]:.9g} {In[0, 1]:.9g} {In[0, 2]:.9g} {In[1, 2]:.9g}"
    )
    object_xml = (
        f'<body name="object" {_pose_attr(T_wo)}>'
        + ('<freejoint name="object_free"/>' if free_object else "")
        + f'<inertial pos="{_fmt(com)}" mass="{mass:.9g}" fullinertia="{full}"/>'
        + "".join(obj_geoms)
        + "</body>"
    )
    table_xml = (
        f'<geom name="table" type="plane" size="1 1 0.01" contype="{table_ct}" '
        f'conaffinity="{table_ca}" condim="3" friction="{mu:.9g} 0.005 0.0001" rgba="0.6 0.6 0.6 1"/>'
        if table
        else ""
    )
    xml = f"""<mujoco model="nearcontact_shake">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep:.9g}" gravity="0 0 -9.81" integrator="implicitfast"
          cone="elliptic" impratio="10" solver="Newton" iterations="50" tolerance="1e-8"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <asset>
    {chr(10).join("    " + a for a in assets + obj_assets).strip()}
  </asset>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1"/>
    {table_xml}
    {object_xml}
    <body name="hand_mocap" mocap="true" {_pose_attr(T_wh)}/>
    <body name="hand_base" {_pose_attr(T_wh)} gravcomp="1">
      <freejoint name="hand_free"/>
      <inertial pos="0 0 0" mass="0.5" diaginertia="0.002 0.002 0.002"/>
{chr(10).join(body_xml)}
    </body>
  </worldbody>
  <equality>
    <weld body1="hand_mocap" body2="hand_base" solref="0.01 1"/>
    {chr(10).join("    " + e for e in equalities).strip()}
  </equality>
  <actuator>
    {chr(10).join("    " + a for a in actuator_xml).strip()}
  </actuator>
</mujoco>
"""
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except Exception as exc:
        raise GraspError(
            f"MuJoCo could not compile the shake scene for hand '{hand.name}': {exc}"
        ) from exc

    jq = {}
    for name in simulated:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"j_{name}")
        jq[name] = int(model.jnt_qposadr[jid])
    acts = [
        (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n), i, a, b)
        for n, i, a, b in actuator_map
    ]
    obj_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
    og = np.array(
        [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"obj_{k}") for k in range(len(pieces))]
    )
    hg = np.array(
        [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in hand_geom_names], dtype=int
    )
    return ShakeScene(
        xml=xml,
        model=model,
        hand=hand,
        object_mesh=obj,
        T_object_hand=T_oh,
        q0=q0,
        T_world_object0=T_wo,
        T_world_hand0=T_wh,
        object_mass=mass,
        mu=float(mu),
        decomposition=method,
        n_object_pieces=len(pieces),
        dof_command_range=cmd_range,
        dof_active=np.array([bool(js) for js in dof_joints]),
        joint_qpos=jq,
        dof_joints=[[(n, a, b) for n, a, b, _ in js] for js in dof_joints],
        actuators=acts,
        object_body=obj_body,
        hand_base_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand_base"),
        mocap_id=int(
            model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand_mocap")]
        ),
        table_geom=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table") if table else -1,
        object_geoms=og,
        hand_geoms=hg,
        object_qpos=int(
            model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "object_free")]
        )
        if free_object
        else -1,
    )


# --------------------------------------------------------------------------- shake test
#: Phase codes recorded in :attr:`ShakeResult.trajectory` ``["phase"]``.
PHASES = ("settle", "close", "lift", "hold", "shake")


@dataclass
class ShakeResult:
    """Outcome and diagnostics of one shake trial (see :func:`shake_test`).

    Attributes
    ----------
    success : bool
        The object was still held at the end.
    reason : str
        ``"held"`` (success) or why it failed: ``"initial_collision"`` (the open hand
        penetrates the object or the table at the pre-grasp pose by more than the
        tolerance), ``"no_contact"`` (no hand-object contact once the fingers stalled),
        ``"not_lifted"`` (the object still touched the table, or rose less than half the
        lift, after the lift), ``"dropped"`` (it touched the table again after lift-off, or
        lost every contact with the hand), ``"slipped"`` (its distance from the palm changed
        by more than ``hold_tolerance``), ``"unstable"`` (the simulation diverged).
    slip_distance : float
        metres: ``|p_end - p_closed|``, the object's COM displacement in the hand frame
        between the end of closing and the end of the trial (or the drop).
    max_slip : float
        metres, the largest such displacement during lift and shake.
    drop_time : float
        Seconds of simulated time (from the trial start) at which the object touched the
        table again or left the hand; NaN when it did not.
    contact_count : int
        Hand-object contacts at the end of the trial.
    contact_count_closed : int
        Hand-object contacts when the fingers stalled.
    final_object_offset : (3,) float
        ``p_end - p_closed`` in the hand frame, metres.
    q_closed : (n_dof,) float
        DOF values when the fingers stalled (read back from the simulated joints).
    closing_time : float
        Seconds from the start of closing to the stall (or to ``max_close_time``).
    stalled : bool
        Whether the fingers stalled before ``max_close_time``.
    lifted : bool
        Whether the object left the table during the lift.
    liftoff_time : float
        Simulated time of lift-off, NaN if never.
    initial_penetration : float
        metres, deepest hand-object / hand-table penetration at the pre-grasp pose (>= 0).
    max_penetration : float
        metres, deepest object contact penetration during the trial.
    max_object_speed : float
        m/s, largest object COM speed (a blow-up check).
    max_kinetic_energy : float
        J, largest object kinetic energy (translation + rotation).
    object_mass : float
        kg.
    n_steps : int
    sim_time : float
        Seconds of simulated time.
    wall_time : float
        Seconds of wall time for the simulation (scene building excluded).
    build_time : float
        Seconds of wall time spent building the scene.
    decomposition : str
        Object collision geometry (``"convex"``, ``"hull"``, ``"coacd"``, ``"vhacd"``).
    T_object_hand : (4, 4) float
        The pose simulated (after the optional seeded noise).
    trajectory : dict of arrays or None
        Sampled at ``record_hz``: ``t (T,)``, ``object_pos (T, 3)`` / ``object_quat (T, 4)``
        and ``hand_pos (T, 3)`` / ``hand_quat (T, 4)`` (world frame, quaternions w, x, y, z),
        ``q (T, n_dof)``, ``phase (T,)`` int (index into :data:`PHASES`),
        ``contacts (T,)`` hand-object contact count, ``qpos (T, nq)`` the MuJoCo state
        (for replay / rendering with the scene's model).
    """

    success: bool
    reason: str
    slip_distance: float
    max_slip: float
    drop_time: float
    contact_count: int
    contact_count_closed: int
    final_object_offset: np.ndarray
    q_closed: np.ndarray
    closing_time: float
    stalled: bool
    lifted: bool
    liftoff_time: float
    initial_penetration: float
    max_penetration: float
    max_object_speed: float
    max_kinetic_energy: float
    object_mass: float
    n_steps: int
    sim_time: float
    wall_time: float
    build_time: float
    decomposition: str
    T_object_hand: np.ndarray
    trajectory: dict | None = None

    @property
    def label(self) -> int:
        """1 for success, 0 for failure."""
        return int(self.success)

    def as_dict(self, trajectory: bool = False) -> dict:
        """JSON-friendly dict (arrays as lists); the trajectory only when asked."""
        out = {}
        for k, v in self.__dict__.items():
            if k == "trajectory":
                if trajectory and v is not None:
                    out[k] = {kk: np.asarray(vv).tolist() for kk, vv in v.items()}
                continue
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, (np.floating, np.integer, np.bool_)):
                v = v.item()
            out[k] = v
        return out

    def summary(self) -> str:
        """A few human-readable lines."""
        dt = "never" if not np.isfinite(self.drop_time) else f"{self.drop_time:.2f} s"
        return "\n".join(
            [
                f"{'SUCCESS' if self.success else 'FAILURE'} ({self.reason})",
                f"  object mass {self.object_mass * 1000:.1f} g, collision: {self.decomposition}",
                f"  closing: {self.closing_time:.2f} s, stalled={self.stalled}, "
                f"contacts {self.contact_count_closed}, q_closed {np.round(self.q_closed, 4).tolist()}",
                f"  lifted={self.lifted}, lift-off at {self.liftoff_time:.2f} s, drop: {dt}",
                f"  slip {self.slip_distance * 1000:.1f} mm (max {self.max_slip * 1000:.1f} mm), "
                f"final offset {np.round(self.final_object_offset * 1000, 1).tolist()} mm, "
                f"end contacts {self.contact_count}",
                f"  initial penetration {self.initial_penetration * 1000:.2f} mm, max penetration "
                f"{self.max_penetration * 1000:.2f} mm, max speed {self.max_object_speed:.3f} m/s",
                f"  {self.n_steps} steps ({self.sim_time:.2f} s simulated) in {self.wall_time:.3f} s "
                f"wall ({self.n_steps / max(self.wall_time, 1e-9):.0f} steps/s), build "
                f"{self.build_time:.3f} s",
            ]
        )


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))  # minimum-jerk profile


def _perturb(T, sigma_xyz, sigma_rpy, seed):
    from ..conventions import rpy_to_matrix

    if sigma_xyz <= 0 and sigma_rpy <= 0:
        return T
    rng = np.random.default_rng(seed)
    dt = rng.normal(0.0, sigma_xyz, 3) if sigma_xyz > 0 else np.zeros(3)
    dr = rng.normal(0.0, sigma_rpy, 3) if sigma_rpy > 0 else np.zeros(3)
    out = np.array(T, dtype=np.float64)
    out[:3, :3] = out[:3, :3] @ rpy_to_matrix(dr)
    out[:3, 3] = out[:3, 3] + dt
    return out


def _shake_axis(axis) -> np.ndarray:
    if isinstance(axis, str):
        table = {"approach": [0, 0, 1], "z": [0, 0, 1], "x": [1, 0, 0], "y": [0, 1, 0]}
        if axis not in table:
            raise ConfigurationError(
                f"shake_axis must be 'approach', 'x', 'y', 'z' or a (3,) vector, got {axis!r}"
            )
        return np.asarray(table[axis], dtype=np.float64)
    a = np.asarray(axis, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) < 1e-12:
        raise ConfigurationError(f"shake_axis must be a non-zero finite (3,) vector, got {axis!r}")
    return a / np.linalg.norm(a)


def shake_test(
    hand,
    obj,
    T_object_hand,
    q0=None,
    *,
    lift: float = 0.10,
    duration: float = 15.0,
    amplitude: float = 0.5,
    frequency: float = 0.5,
    shake_axis="approach",
    seed: int = 0,
    noise_xyz: float = 0.0,
    noise_rpy: float = 0.0,
    mu: float = 0.4,
    density: float = DEFAULT_DENSITY,
    timestep: float = DEFAULT_TIMESTEP,
    grip_force: float = 15.0,
    torsional: float = 0.002,
    decomposition: str = "auto",
    closing_speed: float = 1.0,
    closing_speed_linear: float = 0.05,
    settle_time: float = 0.1,
    max_close_time: float = 4.0,
    stall_velocity: float = 0.02,
    stall_time: float = 0.2,
    lift_time: float = 1.0,
    hold_time: float = 0.3,
    hold_tolerance: float = 0.02,
    penetration_tolerance: float = 0.002,
    control_every: int = 5,
    record_hz: float = 50.0,
    stop_early: bool = True,
    scene: ShakeScene | None = None,
) -> ShakeResult:
    """Run one physical shake trial (paper IV-B.1) and judge it.

    Sequence (simulated time):

    1. *settle* (``settle_time``): the hand is at the pre-grasp pose ``T_object_hand``
       with ``q0`` (the arm's planner brought it there), the object rests on the table.
       A pre-grasp that penetrates the object or the table by more than
       ``penetration_tolerance`` fails at once (``"initial_collision"``).
    2. *close*: each DOF's command ramps from ``q0`` toward the limit its closing
       velocity points to, at ``|dof_velocities[i]| * closing_speed`` rad/s
       (``closing_speed_linear`` m/s for a DOF that drives prismatic joints); DOFs with
       velocity 0 hold ``q0``. The fingers have stalled when every simulated hand joint
       moved on average slower than ``stall_velocity`` (rad/s; m/s x 10 for prismatic
       joints, i.e. 2 mm/s by default) over the last ``stall_time`` seconds; the
       commands then go to the limits (the servos squeeze at their force limit).
       ``max_close_time`` bounds this phase.
    3. *lift*: the arm (mocap) raises the hand by ``lift`` metres along world ``+z`` in
       ``lift_time`` seconds (minimum-jerk profile), then holds ``hold_time``.
    4. *shake*: the wrist rotates about ``shake_axis`` (``"approach"`` = the hand's
       ``+z``; ``"x"``, ``"y"`` or a (3,) vector in the hand frame) through the palm
       centre by ``amplitude * sin(2 pi frequency t)`` radians for ``duration`` seconds,
       the amplitude eased in over the first half period.
    5. *judge*: success when the object never touched the table after lift-off, still
       touches the hand, and its distance from the palm centre differs from the one at the
       stall by at most ``hold_tolerance`` metres.

    Parameters
    ----------
    hand : HandModel
    obj : trimesh.Trimesh or str
        Object frame mesh (metres, COM at the origin) or an object name.
    T_object_hand : (4, 4) float
        Pre-grasp hand pose in the object frame.
    q0 : (n_dof,) float, optional
        Pre-grasp configuration (default: the hand's open configuration).
    seed : int
        Seeds the optional pose noise (``noise_xyz`` metres and ``noise_rpy`` radians,
        Gaussian, applied to ``T_object_hand`` in the hand frame); MuJoCo itself is
        deterministic, so equal inputs and seed give the same result.
    mu, density, timestep, grip_force, torsional, decomposition
        Passed to :func:`build_scene`.
    control_every : int
        The arm and finger commands are updated every ``control_every`` physics steps
        (default 5: 50 Hz at the default 4 ms step).
    record_hz : float
        Trajectory sampling rate (0 disables the trajectory).
    stop_early : bool
        Stop as soon as the outcome is decided (a drop or a failed closing).
    scene : ShakeScene, optional
        A scene from :func:`build_scene` to reuse (its pose, object and parameters win).

    Returns
    -------
    ShakeResult
    """
    mujoco = _mujoco()
    for name, value in (
        ("lift", lift),
        ("duration", duration),
        ("amplitude", amplitude),
        ("frequency", frequency),
        ("settle_time", settle_time),
        ("hold_time", hold_time),
        ("noise_xyz", noise_xyz),
        ("noise_rpy", noise_rpy),
    ):
        if not (np.isfinite(value) and value >= 0):
            raise ConfigurationError(f"{name} must be a finite number >= 0, got {value!r}")
    for name, value in (
        ("closing_speed", closing_speed),
        ("closing_speed_linear", closing_speed_linear),
        ("max_close_time", max_close_time),
        ("lift_time", lift_time),
        ("hold_tolerance", hold_tolerance),
        ("stall_time", stall_time),
        ("stall_velocity", stall_velocity),
    ):
        if not (np.isfinite(value) and value > 0):
            raise ConfigurationError(f"{name} must be a positive finite number, got {value!r}")
    if int(control_every) < 1:
        raise ConfigurationError(f"control_every must be >= 1, got {control_every!r}")
    axis_hand = _shake_axis(shake_axis)

    t_build = time.perf_counter()
    if scene is None:
        obj, T_oh, q0 = _check_inputs(hand, obj, T_object_hand, q0)
        T_oh = _perturb(T_oh, noise_xyz, noise_rpy, seed)
        scene = build_scene(
            hand,
            obj,
            T_oh,
            q0,
            mu=mu,
            density=density,
            timestep=timestep,
            grip_force=grip_force,
            torsional=torsional,
            decomposition=decomposition,
        )
    build_time = time.perf_counter() - t_build
    hand = scene.hand
    m = scene.model
    d = scene.make_data()
    dt = float(m.opt.timestep)
    k = int(control_every)
    n_dof = hand.n_dof

    og, hg, tg = scene.object_geoms, scene.hand_geoms, scene.table_geom
    ob = scene.object_body
    mass = scene.object_mass

    # geom category: 1 object, 2 hand, 4 table; a contact's code is the sum of its two
    cat = np.zeros(m.ngeom, dtype=np.int64)
    cat[og] = 1
    cat[hg] = 2
    if tg >= 0:
        cat[tg] = 4

    def contacts():
        """(hand-object count, object touches table, min object contact distance)."""
        n = d.ncon
        if n == 0:
            return 0, False, math.inf
        con = d.contact  # one binding call per chunk (it dominates the Python cost)
        g = con.geom[:n]
        code = cat[g[:, 0]] + cat[g[:, 1]]
        om = code & 1  # 3 (hand-object) or 5 (table-object): the object's contacts
        if not om.any():
            return 0, False, math.inf
        return (
            int(np.count_nonzero(code == 3)),
            bool((code == 5).any()),
            float(con.dist[:n][om.astype(bool)].min()),
        )

    def hand_pose():
        T = np.eye(4)
        T[:3, :3] = d.xmat[scene.hand_base_body].reshape(3, 3)
        T[:3, 3] = d.xpos[scene.hand_base_body]
        return T

    def object_in_hand():
        Th = hand_pose()
        p = d.xipos[ob] - Th[:3, 3]
        return Th[:3, :3].T @ p

    # ---- driven joints' velocity addresses (stall detection) ----------------------
    vel_adr = []
    vel_scale = []
    for name in scene.joint_qpos:
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"j_{name}")
        vel_adr.append(int(m.jnt_dofadr[jid]))
        vel_scale.append(1.0 if m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE else 10.0)
    vel_adr = np.array(vel_adr, dtype=int)
    pos_adr = np.array(list(scene.joint_qpos.values()), dtype=int)
    vel_scale = np.array(vel_scale)

    # closing direction and speed per DOF
    lim = scene.dof_command_range
    vel = np.asarray(hand.dof_velocities, dtype=np.float64)
    prism = np.zeros(n_dof, bool)
    for j in hand.joints:
        if j.dof >= 0 and j.type == "prismatic":
            prism[j.dof] = True
    speed = np.abs(vel) * np.where(prism, closing_speed_linear, closing_speed)
    goal = np.where(vel > 0, lim[:, 1], np.where(vel < 0, lim[:, 0], scene.q0))
    goal = np.where(scene.dof_active, goal, scene.q0)

    # ---- recording ------------------------------------------------------------------
    rec_every = max(1, int(round(1.0 / (record_hz * dt * k)))) if record_hz > 0 else 0
    traj = {
        key: []
        for key in (
            "t",
            "object_pos",
            "object_quat",
            "hand_pos",
            "hand_quat",
            "q",
            "phase",
            "contacts",
            "qpos",
        )
    }
    state = {
        "chunk": 0,
        "n_ho": 0,
        "max_speed": 0.0,
        "max_ke": 0.0,
        "max_pen": 0.0,
        "unstable": False,
    }

    def record(phase):
        if not rec_every or state["chunk"] % rec_every:
            return
        traj["t"].append(d.time)
        traj["object_pos"].append(d.xpos[ob].copy())
        traj["object_quat"].append(d.xquat[ob].copy())
        traj["hand_pos"].append(d.xpos[scene.hand_base_body].copy())
        traj["hand_quat"].append(d.xquat[scene.hand_base_body].copy())
        traj["q"].append(scene.dof_values(d))
        traj["phase"].append(PHASES.index(phase))
        traj["contacts"].append(state["n_ho"])
        traj["qpos"].append(d.qpos.copy())

    I_body = np.asarray(m.body_inertia[ob])
    va = 0
    if scene.object_qpos >= 0:
        va = int(m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object_free")])

    def step_chunk(phase):
        mujoco.mj_step(m, d, nstep=k)
        state["chunk"] += 1
        n_ho, ot, omin = contacts()
        state["n_ho"] = n_ho
        if scene.object_qpos >= 0:
            lin = d.qvel[va : va + 3]
            ang = d.qvel[va + 3 : va + 6]  # body frame angular velocity
            sp = float(np.linalg.norm(lin))
            ke = 0.5 * mass * sp * sp + 0.5 * float(ang @ (I_body * ang))
            state["max_speed"] = max(state["max_speed"], sp)
            state["max_ke"] = max(state["max_ke"], ke)
            if not (np.isfinite(sp) and sp < 20.0):
                state["unstable"] = True
        if np.isfinite(omin):
            state["max_pen"] = max(state["max_pen"], -omin)
        record(phase)
        return n_ho, ot

    t_wall = time.perf_counter()
    T_wh0 = scene.T_world_hand0.copy()
    nan = math.nan
    result = dict(
        success=False,
        reason="",
        slip_distance=nan,
        max_slip=nan,
        drop_time=nan,
        contact_count=0,
        contact_count_closed=0,
        final_object_offset=np.full(3, nan),
        q_closed=np.array(scene.q0),
        closing_time=nan,
        stalled=False,
        lifted=False,
        liftoff_time=nan,
        initial_penetration=0.0,
    )

    def finish(reason, success=False):
        wall = time.perf_counter() - t_wall
        tr = None
        if rec_every:
            tr = {kk: np.asarray(vv) for kk, vv in traj.items()}
        result.update(
            success=success,
            reason=reason,
            max_penetration=state["max_pen"],
            max_object_speed=state["max_speed"],
            max_kinetic_energy=state["max_ke"],
            object_mass=mass,
            n_steps=int(state["chunk"] * k),
            sim_time=float(d.time),
            wall_time=wall,
            build_time=build_time,
            decomposition=scene.decomposition,
            T_object_hand=np.array(scene.T_object_hand),
            trajectory=tr,
        )
        return ShakeResult(**result)

    # ---- 0. pre-grasp check ---------------------------------------------------------------
    n = d.ncon
    pen = 0.0
    if n:
        g = d.contact.geom[:n]
        dist = d.contact.dist[:n]
        involves_hand = np.isin(g[:, 0], hg) | np.isin(g[:, 1], hg)
        if involves_hand.any():
            pen = max(0.0, -float(dist[involves_hand].min()))
    result["initial_penetration"] = pen
    if pen > penetration_tolerance:
        return finish("initial_collision")

    # ---- 1. settle --------------------------------------------------------------------------
    for _ in range(int(round(settle_time / (dt * k)))):
        step_chunk("settle")

    # ---- 2. close ---------------------------------------------------------------------------
    t0 = d.time
    cmd = np.array(scene.q0, dtype=np.float64)
    stalled = False
    window = max(1, int(round(stall_time / (dt * k))))
    history = []  # simulated joint positions per chunk (stall = mean speed over the window)
    while d.time - t0 < max_close_time:
        tau = d.time - t0 + k * dt
        cmd = scene.q0 + np.sign(goal - scene.q0) * np.minimum(speed * tau, np.abs(goal - scene.q0))
        scene.set_command(d, cmd)
        step_chunk("close")
        if state["unstable"]:
            return finish("unstable")
        history.append(d.qpos[pos_adr] * vel_scale)
        if len(history) > window:
            history.pop(0)
            mean_speed = np.abs(history[-1] - history[0]) / (window * k * dt)
            if not len(mean_speed) or mean_speed.max() < stall_velocity:
                stalled = True
                break
    result["closing_time"] = d.time - t0
    result["stalled"] = stalled
    result["q_closed"] = scene.dof_values(d)
    scene.set_command(d, goal)  # squeeze at the force limit from now on
    n_ho, _ = contacts()[:2]
    result["contact_count_closed"] = n_ho
    p_closed = object_in_hand()
    r_closed = float(np.linalg.norm(p_closed))
    if scene.object_qpos < 0:  # fixed object: only the closing is meaningful
        result.update(
            slip_distance=0.0, max_slip=0.0, final_object_offset=np.zeros(3), contact_count=n_ho
        )
        return finish("fixed_object", success=False)
    if n_ho == 0 and stop_early:
        result.update(slip_distance=0.0, max_slip=0.0, final_object_offset=np.zeros(3))
        return finish("no_contact")

    max_slip = 0.0
    z0 = float(d.xipos[ob][2])

    def slip_now():
        return float(np.linalg.norm(object_in_hand() - p_closed))

    # ---- 3. lift ----------------------------------------------------------------------------
    t0 = d.time
    liftoff = nan
    n_lift = int(round(lift_time / (dt * k)))
    for i in range(n_lift):
        s = _smoothstep((i + 1) / n_lift)
        d.mocap_pos[scene.mocap_id] = T_wh0[:3, 3] + [0.0, 0.0, lift * s]
        n_ho, ot = step_chunk("lift")
        if state["unstable"]:
            return finish("unstable")
        if not ot and not np.isfinite(liftoff):
            liftoff = float(d.time)
        elif ot and np.isfinite(liftoff):  # touched down again during the lift
            result["drop_time"] = float(d.time)
        max_slip = max(max_slip, slip_now())
    for _ in range(int(round(hold_time / (dt * k)))):
        n_ho, ot = step_chunk("hold")
        if ot and np.isfinite(liftoff) and not np.isfinite(result["drop_time"]):
            result["drop_time"] = float(d.time)
        max_slip = max(max_slip, slip_now())
    result["liftoff_time"] = liftoff
    rise = float(d.xipos[ob][2]) - z0
    lifted = np.isfinite(liftoff) and not ot and rise > 0.5 * lift
    result["lifted"] = bool(lifted)

    def fail_state(reason):
        off = object_in_hand() - p_closed
        result.update(
            slip_distance=float(np.linalg.norm(off)),
            max_slip=max(max_slip, float(np.linalg.norm(off))),
            final_object_offset=off,
            contact_count=state["n_ho"],
        )
        return finish(reason)

    if not lifted:
        return fail_state("not_lifted")
    if np.isfinite(result["drop_time"]) and stop_early:
        return fail_state("dropped")

    # ---- 4. shake ---------------------------------------------------------------------------
    R0 = T_wh0[:3, :3]
    axis_world = R0 @ axis_hand
    p_lift = T_wh0[:3, 3] + [0.0, 0.0, lift]
    q_wh0 = _quat(R0)
    t0 = d.time
    ease = 0.5 / frequency if frequency > 0 else 0.0
    n_shake = int(round(duration / (dt * k)))
    from ..conventions import axis_angle_to_matrix

    for i in range(n_shake):
        tau = (i + 1) * k * dt
        env = _smoothstep(tau / ease) if ease > 0 else 1.0
        theta = amplitude * env * math.sin(2.0 * math.pi * frequency * tau)
        R = axis_angle_to_matrix(axis_world, theta) @ R0
        d.mocap_pos[scene.mocap_id] = p_lift
        d.mocap_quat[scene.mocap_id] = _quat(R) if theta != 0 else q_wh0
        n_ho, ot = step_chunk("shake")
        if state["unstable"]:
            return finish("unstable")
        s = slip_now()
        max_slip = max(max_slip, s)
        if (ot or n_ho == 0) and not np.isfinite(result["drop_time"]):
            result["drop_time"] = float(d.time)
            if stop_early:
                break
    off = object_in_hand() - p_closed
    result.update(
        slip_distance=float(np.linalg.norm(off)),
        max_slip=max_slip,
        final_object_offset=off,
        contact_count=state["n_ho"],
    )
    if np.isfinite(result["drop_time"]):
        return finish("dropped")
    if abs(float(np.linalg.norm(object_in_hand())) - r_closed) > hold_tolerance:
        return finish("slipped")
    return finish("held", success=True)
