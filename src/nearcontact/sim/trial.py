"""One shake trial (paper IV-B.1): settle, close, lift, shake, judge.

The paper labels each grasp by executing it on a WAM arm with a Barrett hand: close the
fingers, lift the object, rotate the wrist back and forth for 15 s; the grasp succeeds when
the object is still held. :func:`shake_test` rebuilds that test in MuJoCo, headless and
deterministic, from any :class:`~nearcontact.hands.model.HandModel` and any object mesh;
:class:`ShakeTrial` runs it on a compiled :class:`~nearcontact.sim.scene.ShakeScene`, one
method per phase, its state in attributes.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..conventions import axis_angle_to_matrix, matrix_to_quat, rpy_to_matrix
from ._mujoco import import_mujoco
from .config import ShakeConfig
from .inputs import check_grasp_inputs
from .result import PHASES, ShakeResult
from .scene import ShakeScene, build_scene

__all__ = ["ShakeTrial", "shake_test"]

#: Shake-axis names -> unit vectors in the hand frame.
_AXES = {
    "approach": (0.0, 0.0, 1.0),
    "z": (0.0, 0.0, 1.0),
    "x": (1.0, 0.0, 0.0),
    "y": (0.0, 1.0, 0.0),
}
#: Geom categories: a contact's code is the sum of its two geoms' categories.
_OBJECT, _HAND, _TABLE = 1, 2, 4
#: Object speed (m/s) above which the simulation is deemed diverged.
_MAX_OBJECT_SPEED = 20.0
_TRAJECTORY_KEYS = (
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


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))  # minimum-jerk profile


def perturb_pose(T, sigma_xyz: float, sigma_rpy: float, seed) -> np.ndarray:
    """``T`` (4, 4) with seeded Gaussian noise: roll-pitch-yaw ``sigma_rpy`` (rad) applied in
    the hand frame, translation ``sigma_xyz`` (m) in the object frame; ``T`` itself when
    both sigmas are 0."""
    if sigma_xyz <= 0 and sigma_rpy <= 0:
        return T
    rng = np.random.default_rng(seed)
    dt = rng.normal(0.0, sigma_xyz, 3) if sigma_xyz > 0 else np.zeros(3)
    dr = rng.normal(0.0, sigma_rpy, 3) if sigma_rpy > 0 else np.zeros(3)
    out = np.array(T, dtype=np.float64)
    out[:3, :3] = out[:3, :3] @ rpy_to_matrix(dr)
    out[:3, 3] = out[:3, 3] + dt
    return out


class ShakeTrial:
    """A shake trial on one compiled scene; :meth:`run` it once.

    The phases (:meth:`pre_grasp`, :meth:`settle`, :meth:`close`, :meth:`lift`,
    :meth:`shake`) each return ``None`` to go on or the reason the trial ends; the
    outcome fields of :class:`~nearcontact.sim.result.ShakeResult` are attributes of the
    trial, filled in as the phases run.

    Parameters
    ----------
    scene : ShakeScene
    config : ShakeConfig
        Its trial fields are used (the scene fields were fixed when the scene was built).
    build_time : float
        Seconds spent building the scene (reported).
    """

    def __init__(self, scene: ShakeScene, config: ShakeConfig, build_time: float = 0.0):
        self.mujoco = import_mujoco()
        self.scene, self.cfg, self.build_time = scene, config, float(build_time)
        self.model = m = scene.model
        self.data = scene.make_data()
        self.dt = float(m.opt.timestep)
        self.k = int(config.control_every)
        self._setup_contacts()
        self._setup_closing()
        rec = config.record_hz
        self.rec_every = max(1, int(round(1.0 / (rec * self.dt * self.k)))) if rec > 0 else 0
        self.trajectory = {key: [] for key in _TRAJECTORY_KEYS}
        self.I_body = np.asarray(m.body_inertia[scene.object_body])
        # running state
        self.chunk = 0
        self.n_ho = 0
        self.max_speed = self.max_ke = self.max_pen = 0.0
        self.unstable = False
        self.peak_slip = 0.0
        self.p_closed = np.zeros(3)
        self.r_closed = 0.0
        self.t_wall = time.perf_counter()
        # outcome fields
        nan = math.nan
        self.slip_distance = self.max_slip = self.drop_time = nan
        self.contact_count = self.contact_count_closed = 0
        self.final_object_offset = np.full(3, nan)
        self.q_closed = np.array(scene.q0)
        self.closing_time = self.liftoff_time = nan
        self.stalled = self.lifted = False
        self.initial_penetration = 0.0

    def _setup_contacts(self) -> None:
        s = self.scene
        cat = np.zeros(self.model.ngeom, dtype=np.int64)
        cat[s.object_geoms] = _OBJECT
        cat[s.hand_geoms] = _HAND
        if s.table_geom >= 0:
            cat[s.table_geom] = _TABLE
        self.category = cat

    def _setup_closing(self) -> None:
        """Stall-detection addresses and each DOF's closing goal and speed."""
        s, cfg, hand = self.scene, self.cfg, self.scene.hand
        self.pos_adr = np.array(list(s.joint_qpos.values()), dtype=int)
        revolute = [hand.joints[hand.joint_index(n)].type == "revolute" for n in s.joint_qpos]
        self.vel_scale = np.where(revolute, 1.0, 10.0)  # m/s x 10 ~ rad/s at a 10 cm finger
        lim = s.dof_command_range
        vel = np.asarray(hand.dof_velocities, dtype=np.float64)
        prism = np.zeros(hand.n_dof, bool)
        for j in hand.joints:
            if j.dof >= 0 and j.type == "prismatic":
                prism[j.dof] = True
        self.speed = np.abs(vel) * np.where(prism, cfg.closing_speed_linear, cfg.closing_speed)
        goal = np.where(vel > 0, lim[:, 1], np.where(vel < 0, lim[:, 0], s.q0))
        self.goal = np.where(s.dof_active, goal, s.q0)
        # per servo: target at q0, at the goal, and its rate toward the goal (m or rad / s)
        self.target0 = s.servo_targets(s.q0)
        self.target_goal = s.servo_targets(self.goal)
        a = np.array([a for _, _, a, _ in s.actuators], dtype=np.float64)
        dof = np.array([i for _, i, _, _ in s.actuators], dtype=int)
        self.target_rate = np.abs(a) * self.speed[dof] if len(dof) else np.zeros(0)
        self.squeezing = False

    # ------------------------------------------------------------------ measurements
    def contacts(self):
        """(hand-object contact count, object touches table, min object contact distance)."""
        d = self.data
        n = d.ncon
        if n == 0:
            return 0, False, math.inf
        con = d.contact  # one binding call per chunk (it dominates the Python cost)
        g = con.geom[:n]
        code = self.category[g[:, 0]] + self.category[g[:, 1]]
        om = code & _OBJECT  # hand-object (3) or table-object (5): the object's contacts
        if not om.any():
            return 0, False, math.inf
        return (
            int(np.count_nonzero(code == _OBJECT + _HAND)),
            bool((code == _OBJECT + _TABLE).any()),
            float(con.dist[:n][om.astype(bool)].min()),
        )

    def object_in_hand(self) -> np.ndarray:
        """The object's COM in the current hand frame, (3,) metres."""
        d, b = self.data, self.scene.hand_base_body
        R = d.xmat[b].reshape(3, 3)
        return R.T @ (d.xipos[self.scene.object_body] - d.xpos[b])

    def slip_now(self) -> float:
        return float(np.linalg.norm(self.object_in_hand() - self.p_closed))

    def step(self, phase: str):
        """``control_every`` physics steps, then the checks; returns (n_ho, on_table)."""
        d, s = self.data, self.scene
        if self.squeezing and self.cfg.speed_limited:
            s.set_targets(d, self.target_goal)
        self.mujoco.mj_step(self.model, d, nstep=self.k)
        self.chunk += 1
        n_ho, on_table, omin = self.contacts()
        self.n_ho = n_ho
        if s.object_qpos >= 0:
            va = s.object_dof
            lin = d.qvel[va : va + 3]
            ang = d.qvel[va + 3 : va + 6]  # body frame angular velocity
            sp = float(np.linalg.norm(lin))
            ke = 0.5 * s.object_mass * sp * sp + 0.5 * float(ang @ (self.I_body * ang))
            self.max_speed = max(self.max_speed, sp)
            self.max_ke = max(self.max_ke, ke)
            if not (np.isfinite(sp) and sp < _MAX_OBJECT_SPEED):
                self.unstable = True
        if np.isfinite(omin):
            self.max_pen = max(self.max_pen, -omin)
        if self.rec_every and not self.chunk % self.rec_every:
            self._record(phase)
        return n_ho, on_table

    def _record(self, phase: str) -> None:
        d, s, tr = self.data, self.scene, self.trajectory
        tr["t"].append(d.time)
        tr["object_pos"].append(d.xpos[s.object_body].copy())
        tr["object_quat"].append(d.xquat[s.object_body].copy())
        tr["hand_pos"].append(d.xpos[s.hand_base_body].copy())
        tr["hand_quat"].append(d.xquat[s.hand_base_body].copy())
        tr["q"].append(s.dof_values(d))
        tr["phase"].append(PHASES.index(phase))
        tr["contacts"].append(self.n_ho)
        tr["qpos"].append(d.qpos.copy())

    def _n_chunks(self, seconds: float) -> int:
        return int(round(seconds / (self.dt * self.k)))

    def _end_offsets(self, max_slip: float) -> None:
        """Slip fields from the object's offset in the hand since the stall."""
        off = self.object_in_hand() - self.p_closed
        self.slip_distance = float(np.linalg.norm(off))
        self.max_slip = max_slip
        self.final_object_offset = off
        self.contact_count = self.n_ho

    # ------------------------------------------------------------------ phases
    def pre_grasp(self):
        """0. The open hand at the pre-grasp pose must not penetrate anything."""
        d, hg = self.data, self.scene.hand_geoms
        n = d.ncon
        pen = 0.0
        if n:
            g = d.contact.geom[:n]
            dist = d.contact.dist[:n]
            involves_hand = np.isin(g[:, 0], hg) | np.isin(g[:, 1], hg)
            if involves_hand.any():
                pen = max(0.0, -float(dist[involves_hand].min()))
        self.initial_penetration = pen
        return "initial_collision" if pen > self.cfg.penetration_tolerance else None

    def settle(self):
        """1. The object rests on the table for ``settle_time``."""
        for _ in range(self._n_chunks(self.cfg.settle_time)):
            self.step("settle")

    def close(self):
        """2. Advance each servo's target toward its goal until the fingers stall.

        The target moves at the DOF's closing speed; with ``speed_limited`` it is also
        kept within the servo's saturation error of the joint (a blocked finger pushes at
        its force limit; released, it goes on at the closing speed, not faster)."""
        d, s, cfg, k, dt = self.data, self.scene, self.cfg, self.k, self.dt
        t0 = d.time
        window = max(1, self._n_chunks(cfg.stall_time))
        history = []  # simulated joint positions per chunk (stall = mean speed over the window)
        target = self.target0.copy()
        span = self.target_goal - self.target0
        direction, reach = np.sign(span), np.abs(span)
        while d.time - t0 < cfg.max_close_time:
            if cfg.speed_limited:
                moved = np.minimum(np.abs(target + direction * self.target_rate * k * dt
                                          - self.target0), reach)  # fmt: skip
                target = s.set_targets(d, self.target0 + direction * moved)
            else:  # the ramp of the earlier versions: the command runs ahead of a blocked joint
                tau = d.time - t0 + k * dt
                target = s.set_targets(
                    d, self.target0 + direction * np.minimum(self.target_rate * tau, reach), False
                )
            self.step("close")
            if self.unstable:
                return "unstable"
            history.append(d.qpos[self.pos_adr] * self.vel_scale)
            if len(history) > window:
                history.pop(0)
                mean_speed = np.abs(history[-1] - history[0]) / (window * k * dt)
                if not len(mean_speed) or mean_speed.max() < cfg.stall_velocity:
                    self.stalled = True
                    break
        self.closing_time = d.time - t0
        self.q_closed = s.dof_values(d)
        # squeeze at the force limit from now on
        s.set_targets(d, self.target_goal, lead=cfg.speed_limited)
        self.squeezing = True
        n_ho = self.contacts()[0]
        self.contact_count_closed = n_ho
        self.p_closed = self.object_in_hand()
        self.r_closed = float(np.linalg.norm(self.p_closed))
        if s.object_qpos < 0 or (n_ho == 0 and cfg.stop_early):
            self.slip_distance = self.max_slip = 0.0
            self.final_object_offset = np.zeros(3)
            self.contact_count = n_ho
            return "fixed_object" if s.object_qpos < 0 else "no_contact"
        return None

    def lift(self):
        """3. Raise the hand by ``lift`` in ``lift_time`` (minimum jerk), hold ``hold_time``.

        With the ``"free"`` support the object's weight comes on here, as the lift starts."""
        d, s, cfg = self.data, self.scene, self.cfg
        if s.support == "free":
            s.set_object_weight(True)
        z0 = float(d.xipos[s.object_body][2])
        p0 = s.T_world_hand0[:3, 3]
        liftoff = math.nan
        on_table = self.contacts()[1]
        n_lift = self._n_chunks(cfg.lift_time)
        for i in range(n_lift):
            d.mocap_pos[s.mocap_id] = p0 + [0.0, 0.0, cfg.lift * _smoothstep((i + 1) / n_lift)]
            _, on_table = self.step("lift")
            if self.unstable:
                return "unstable"
            if not on_table and not np.isfinite(liftoff):
                liftoff = float(d.time)
            elif on_table and np.isfinite(liftoff):  # touched down again during the lift
                self.drop_time = float(d.time)
            self.peak_slip = max(self.peak_slip, self.slip_now())
        for _ in range(self._n_chunks(cfg.hold_time)):
            _, on_table = self.step("hold")
            if on_table and np.isfinite(liftoff) and not np.isfinite(self.drop_time):
                self.drop_time = float(d.time)
            self.peak_slip = max(self.peak_slip, self.slip_now())
        self.liftoff_time = liftoff
        rise = float(d.xipos[s.object_body][2]) - z0
        self.lifted = bool(np.isfinite(liftoff) and not on_table and rise > 0.5 * cfg.lift)
        if not self.lifted or (np.isfinite(self.drop_time) and cfg.stop_early):
            off = float(np.linalg.norm(self.object_in_hand() - self.p_closed))
            self._end_offsets(max(self.peak_slip, off))
            return "not_lifted" if not self.lifted else "dropped"
        return None

    def shake(self):
        """4. Rotate the wrist ``amplitude * sin(2 pi frequency t)`` for ``duration``; judge."""
        d, s, cfg, k, dt = self.data, self.scene, self.cfg, self.k, self.dt
        R0 = s.T_world_hand0[:3, :3]
        axis = cfg.shake_axis
        axis_world = R0 @ np.asarray(_AXES[axis] if isinstance(axis, str) else axis)
        p_lift = s.T_world_hand0[:3, 3] + [0.0, 0.0, cfg.lift]
        q_wh0 = matrix_to_quat(R0)
        ease = 0.5 / cfg.frequency if cfg.frequency > 0 else 0.0
        for i in range(self._n_chunks(cfg.duration)):
            tau = (i + 1) * k * dt
            env = _smoothstep(tau / ease) if ease > 0 else 1.0
            theta = cfg.amplitude * env * math.sin(2.0 * math.pi * cfg.frequency * tau)
            R = axis_angle_to_matrix(axis_world, theta) @ R0
            d.mocap_pos[s.mocap_id] = p_lift
            d.mocap_quat[s.mocap_id] = matrix_to_quat(R) if theta != 0 else q_wh0
            n_ho, on_table = self.step("shake")
            if self.unstable:
                return "unstable"
            self.peak_slip = max(self.peak_slip, self.slip_now())
            if (on_table or n_ho == 0) and not np.isfinite(self.drop_time):
                self.drop_time = float(d.time)
                if cfg.stop_early:
                    break
        self._end_offsets(self.peak_slip)
        if np.isfinite(self.drop_time):
            return "dropped"
        if abs(float(np.linalg.norm(self.object_in_hand())) - self.r_closed) > cfg.hold_tolerance:
            return "slipped"
        return "held"

    # ------------------------------------------------------------------ run
    def run(self) -> ShakeResult:
        """Run the phases in order until one decides the outcome."""
        self.t_wall = time.perf_counter()
        if self.scene.support == "free":  # a reused scene starts weightless again
            self.scene.set_object_weight(False)
        reason = self.pre_grasp() or self.settle() or self.close() or self.lift() or self.shake()
        return self.result(reason)

    def result(self, reason: str) -> ShakeResult:
        """The :class:`ShakeResult` of the trial ended for ``reason``."""
        wall = time.perf_counter() - self.t_wall
        tr = None
        if self.rec_every:
            tr = {key: np.asarray(v) for key, v in self.trajectory.items()}
        s = self.scene
        return ShakeResult(
            success=reason == "held",
            reason=reason,
            slip_distance=self.slip_distance,
            max_slip=self.max_slip,
            drop_time=self.drop_time,
            contact_count=self.contact_count,
            contact_count_closed=self.contact_count_closed,
            final_object_offset=self.final_object_offset,
            q_closed=self.q_closed,
            closing_time=self.closing_time,
            stalled=self.stalled,
            lifted=self.lifted,
            liftoff_time=self.liftoff_time,
            initial_penetration=self.initial_penetration,
            max_penetration=self.max_pen,
            max_object_speed=self.max_speed,
            max_kinetic_energy=self.max_ke,
            object_mass=s.object_mass,
            n_steps=int(self.chunk * self.k),
            sim_time=float(self.data.time),
            wall_time=wall,
            build_time=self.build_time,
            decomposition=s.decomposition,
            T_object_hand=np.array(s.T_object_hand),
            trajectory=tr,
        )


def shake_test(
    hand,
    obj,
    T_object_hand,
    q0=None,
    config: ShakeConfig | None = None,
    *,
    seed: int = 0,
    scene: ShakeScene | None = None,
    **overrides,
) -> ShakeResult:
    """Run one physical shake trial (paper IV-B.1) and judge it.

    Sequence (simulated time; the settings are fields of :class:`ShakeConfig`):

    1. *settle* (``settle_time``): the hand is at the pre-grasp pose ``T_object_hand``
       with ``q0`` (the arm's planner brought it there), the object rests on the table
       (``support="table"``) or floats weightless where it is (``support="free"``: no
       table; its weight comes on when the lift starts).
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
    obj : trimesh.Trimesh, PreparedObject, str or path
        Object frame mesh (metres, COM at the origin), a prepared object (its mesh),
        or an object name / mesh path.
    T_object_hand : (4, 4) float
        Pre-grasp hand pose in the object frame.
    q0 : (n_dof,) float, optional
        Pre-grasp configuration (default: the hand's open configuration).
    config : ShakeConfig, optional
        The settings (default ``ShakeConfig()``).
    seed : int
        Seeds the optional pose noise (``config.noise_xyz`` metres and
        ``config.noise_rpy`` radians, Gaussian, applied to ``T_object_hand`` in the hand
        frame); MuJoCo itself is deterministic, so equal inputs and seed give the same
        result.
    scene : ShakeScene, optional
        A scene from :func:`~nearcontact.sim.scene.build_scene` to reuse: its pose,
        object and scene settings win over ``hand``, ``obj``, ``T_object_hand``, ``q0``,
        the scene fields of ``config`` and the pose noise.
    **overrides
        :class:`ShakeConfig` fields overriding ``config`` (``duration=2.0``, ...).

    Returns
    -------
    ShakeResult

    Raises
    ------
    ConfigurationError, GraspError
        Bad settings, hand, object, pose or configuration (before anything runs).
    TypeError
        An override that is not a :class:`ShakeConfig` field.
    """
    cfg = (ShakeConfig() if config is None else config).replace(**overrides)
    import_mujoco()
    t_build = time.perf_counter()
    if scene is None:
        obj, T_oh, q0 = check_grasp_inputs(hand, obj, T_object_hand, q0)
        T_oh = perturb_pose(T_oh, cfg.noise_xyz, cfg.noise_rpy, seed)
        scene = build_scene(hand, obj, T_oh, q0, cfg)
    build_time = time.perf_counter() - t_build
    return ShakeTrial(scene, cfg, build_time=build_time).run()
