"""The entry points of the closing: :func:`close_hand` and :func:`link_distances`."""

from __future__ import annotations

import numpy as np

from ...conventions import CONTACT_THRESHOLD, as_transforms
from ...errors import GraspError
from .advance import ClosingState, Drive, close_kernel
from .bounds import distance_kernel, object_geometry
from .compliant import compliant_phase, resolve_jaw
from .constants import (
    COMPLIANT_MAX_STEPS,
    LIMIT_REACHED,
    PATCH_MIN_EXTENT,
    PHASE_LIMIT,
    PHASE_MAX_STEPS,
    STOP_LIMIT,
    STOP_MAX_STEPS,
    STOP_STATIC,
)
from .merging import contact_rows, merge_contact_rows, patch_extremes, split_contacts
from .result import ClosingResult
from .samples import hand_geometry
from .selfcollision import no_pairs, pair_distance_kernel, self_geometry
from .trajectory import (
    coupled_joint_values,
    end_times,
    first_contact_index,
    gap_index,
    sample_count,
    sample_trajectory,
)


class _Closing:
    """One call's hand, object and poses, and the distance evaluation they share."""

    def __init__(self, hand, obj, T_oh):
        self.T_oh = T_oh  # (B, 4, 4), validated
        self.hand = hand
        self.obj, self.og = object_geometry(obj)
        self.hg = hand_geometry(hand, self.og.band)
        self.kin = hand.kinematic_arrays

    @property
    def B(self) -> int:
        return len(self.T_oh)

    def geometry(self):
        """The kernels' geometry bundles ``(hs, ob, og, lg)``."""
        return self.hg.samples, self.og.arrays, self.og.grid, self.hg.link_grid

    def distances(self, rows, jv, link_on=None) -> np.ndarray:
        """``(len(rows), L)`` link distances of grasps ``rows`` at joint values ``jv``
        (``inf`` for links without geometry or off in ``link_on (len(rows), L)``)."""
        T_hl = self.hand.forward_kinematics_joints(jv)
        L = self.hand.n_links
        out = np.empty((len(rows), L))
        on = np.broadcast_to(self.hg.samples.has_mesh, (len(rows), L))
        link_on = np.ascontiguousarray(on if link_on is None else on & link_on)
        distance_kernel(self.T_oh[rows], T_hl, link_on, *self.geometry(), out)
        return out


def _check_options(threshold, near_contact_gap, trajectory_dt) -> float:
    threshold = float(threshold)
    if not (np.isfinite(threshold) and threshold > 0):
        raise GraspError(f"threshold must be a positive number of metres, got {threshold}")
    if near_contact_gap is not None and not (near_contact_gap >= 0):
        raise GraspError(f"near_contact_gap must be >= 0 metres, got {near_contact_gap}")
    if not (trajectory_dt > 0):
        raise GraspError(f"trajectory_dt must be > 0, got {trajectory_dt}")
    return threshold


def _initial_state(hand, T_oh, q) -> tuple[ClosingState, np.ndarray]:
    """The state at the pre-shapes ``q`` (B, D) and the DOFs' target limits."""
    B, D, J = len(q), hand.n_dof, hand.n_joints
    vel = np.asarray(hand.dof_velocities, float)
    lim = hand.dof_limits
    target = np.where(vel > 0, lim[:, 1], np.where(vel < 0, lim[:, 0], 0.0))
    active = np.broadcast_to((vel != 0), (B, D)).copy()
    reason = np.where(active, STOP_MAX_STEPS, STOP_STATIC).astype(np.int8)
    at_target = active & (np.abs(q - target) <= LIMIT_REACHED)
    reason[at_target] = STOP_LIMIT
    active &= ~at_target
    state = ClosingState(
        T_oh=T_oh,
        q=q,
        q_start=q.copy(),
        active=active,
        reason=reason,
        frozen=np.zeros((B, J), bool),
        fval=np.zeros((B, J)),
        frozen_q=np.full((B, J), np.nan),
        t_first=np.full(B, np.inf),
        n_iter=np.zeros(B, np.int64),
    )
    return state, target


def _drive(hand, hg, target, max_steps: int, threshold: float, sg=None) -> Drive:
    """The :class:`Drive` bundle; with self-collision (``sg``, a
    :class:`~.selfcollision.SelfGeometry`) its merged DOF groups (one clock)."""
    groups = (hg.dof_group, hg.n_groups, hg.link_group) if sg is None else (
        sg.dof_group, sg.n_groups, sg.link_group
    )  # fmt: skip
    vel = np.asarray(hand.dof_velocities, float)
    dof = hand.kinematic_arrays.dof
    absmv = np.abs(hand.kinematic_arrays.multiplier) * np.where(
        dof >= 0, np.abs(vel[np.maximum(dof, 0)]), 0.0
    )
    return Drive(
        vel=vel,
        target=target,
        absmv=absmv,
        U=hand.ancestor_mask,
        speed=hg.speed,
        link_group=groups[2],
        dof_group=groups[0],
        n_groups=int(groups[1]),
        breakaway=np.asarray(hand.breakaway, dtype=np.bool_),
        max_steps=int(max_steps),
        thr=threshold,
        self_collision=sg is not None,
    )


class _SelfCheck:
    """Self-collision of one call: the pairs, which are ignored per grasp (within the
    threshold at the start), and the pair distances of a configuration."""

    def __init__(self, c: _Closing, on: bool, jv0, threshold: float):
        self.c = c
        self.sg = self_geometry(c.hand, c.hg) if on else None
        self.pairs = np.zeros((0, 2), np.int64) if self.sg is None else self.sg.pairs
        self.ignore = np.zeros((c.B, 0), bool)
        self.ignore = self.distances(jv0) <= threshold
        self.bundle = (
            no_pairs(c.B, c.hand.n_links)
            if self.sg is None
            else self.sg.bundle(np.ascontiguousarray(self.ignore), c.og.band)
        )

    def distances(self, jv) -> np.ndarray:
        """``(B, NP)`` pair distances at joint values ``jv`` (B, n_joints)."""
        out = np.empty((len(jv), len(self.pairs)))
        if self.sg is not None and out.size:
            T_hl = self.c.hand.forward_kinematics_joints(jv)
            sc = self.sg.bundle(self.ignore, self.c.og.band)
            pair_distance_kernel(T_hl, self.c.hg.samples, self.c.hg.link_grid, sc, out)
        return out


def _contacts(c: _Closing, T_hl, d_fin, threshold, merge, patch_points, patch_radius):
    """``(merged, raw)`` per-grasp contacts of the final state."""
    from ..contacts import DEFAULT_PATCH_RADIUS

    pairs = np.argwhere(d_fin <= threshold).astype(np.int64)
    rows, links, starts = contact_rows(pairs, c.T_oh, T_hl, threshold, *c.geometry())
    raw = split_contacts(rows, links, starts)
    if not merge:
        return raw, raw
    radius = DEFAULT_PATCH_RADIUS if patch_radius is None else float(patch_radius)
    prow, plink, pst, labels = merge_contact_rows(rows, links, starts, radius)
    if patch_points > 1:
        prow, plink, pst = patch_extremes(
            rows, links, starts, labels, prow, plink, pst, patch_points, PATCH_MIN_EXTENT
        )
    return split_contacts(prow, plink, pst), raw


class _Final:
    """The closing's final state: DOF and joint values, link poses and distances, contacts."""

    def __init__(self, c: _Closing, state, contact_opts):
        self.q = state.q
        self.jv = coupled_joint_values(c.kin, state.q, state.frozen, state.fval)
        T_hl = c.hand.forward_kinematics_joints(self.jv)
        self.d = c.distances(np.arange(c.B), self.jv)
        self.merged, self.raw = _contacts(c, T_hl, self.d, *contact_opts)
        self.T_oh = c.T_oh
        self.shift = np.zeros((c.B, 3))
        self.phase = np.zeros(c.B, dtype=np.int8)


def _phase_distances(c: _Closing):
    """``distances(T (b, 4, 4), q (b, D), link_on=None) -> (b, L)`` for the compliant
    phase (no frozen joints: a jaw DOF has no breakaway)."""
    J = c.hand.n_joints

    def distances(T, q, link_on=None):
        sub = _Closing(c.hand, c.obj, np.ascontiguousarray(T))
        jv = coupled_joint_values(c.kin, q, np.zeros((len(q), J), bool), np.zeros((len(q), J)))
        return sub.distances(np.arange(len(q)), jv, link_on)

    return distances


def _compliant_end(c: _Closing, jaw, state, fin: _Final, initial_collision, contact_opts):
    """Run the compliant phase (:mod:`.compliant`) after the rigid closing and replace the
    final state of the grasps it moved by the one at their end pose and configuration."""
    threshold = contact_opts[0]
    ph = compliant_phase(
        c.hand, c.obj, c.T_oh, state.q, fin.merged, fin.d, jaw,
        threshold=threshold, distances=_phase_distances(c), max_steps=COMPLIANT_MAX_STEPS,
        skip=initial_collision,
    )  # fmt: skip
    fin.phase = ph.reason
    m = np.flatnonzero(ph.moved)
    if m.size == 0:
        return
    fin.q, fin.T_oh, fin.shift = ph.q, ph.T_object_hand, ph.shift
    fin.jv = fin.jv.copy()
    fin.jv[m] = coupled_joint_values(c.kin, ph.q[m], state.frozen[m], state.fval[m])
    sub = _Closing(c.hand, c.obj, np.ascontiguousarray(ph.T_object_hand[m]))
    fin.d = fin.d.copy()
    fin.d[m] = sub.distances(np.arange(m.size), fin.jv[m])
    merged, raw = _contacts(
        sub, c.hand.forward_kinematics_joints(fin.jv[m]), fin.d[m], *contact_opts
    )
    for k, b in enumerate(m):
        fin.merged[b], fin.raw[b] = merged[k], raw[k]
    d = jaw.dof
    state.reason[m[ph.reason[m] == PHASE_LIMIT], d] = STOP_LIMIT
    state.reason[m[ph.reason[m] == PHASE_MAX_STEPS], d] = STOP_MAX_STEPS


def _near_contact(c: _Closing, state, dt, record, gap):
    """Trajectory ``(traj, traj_q, traj_t)`` (None unless recorded or needed), the
    near-contact sample index and its DOF and joint values."""
    vel = np.asarray(c.hand.dof_velocities, float)
    args = (c.kin, state.q_start, state.q, vel, state.frozen_q, state.fval, state.frozen)
    n_samples = sample_count(end_times(state.q, state.q_start, vel), dt)
    k_first = first_contact_index(state.t_first, dt, n_samples)
    traj = traj_q = traj_t = None
    if record or gap is not None:
        traj_t = np.arange(n_samples) * dt
        traj_q, traj = sample_trajectory(*args, np.broadcast_to(traj_t, (c.B, n_samples)))
    k_near = k_first
    if gap is not None:
        k_near = gap_index(traj, k_first, float(gap), c.distances)
    nq, njv = sample_trajectory(*args, (k_near * dt)[:, None])
    if not record:
        traj = traj_q = traj_t = None
    return (traj, traj_q, traj_t), k_near, nq[:, 0], njv[:, 0]


def close_hand(
    hand,
    obj,
    T_object_hand,
    q0=None,
    *,
    threshold: float = CONTACT_THRESHOLD,
    near_contact_gap: float | None = None,
    max_steps: int = 400,
    record_trajectory: bool = True,
    trajectory_dt: float = 0.02,
    merge_contacts: bool = True,
    patch_points: int = 4,
    patch_radius: float | None = None,
    compliant: bool | None = None,
    self_collision: bool = True,
) -> ClosingResult:
    """Close ``hand`` on ``obj`` from ``q0`` at the poses ``T_object_hand`` (auto-grasp).

    Parameters
    ----------
    hand : HandModel
    obj : trimesh.Trimesh, str or PreparedObject
        The object (object frame); meshes and names are prepared with
        :func:`~nearcontact.geometry.prepared.as_prepared` (cached per object only for
        prepared objects, so pass one when closing repeatedly).
    T_object_hand : (4, 4) or (B, 4, 4) float
        Hand poses in the object frame (metres).
    q0 : (n_dof,) or (B, n_dof) float, optional
        Pre-shapes; default :meth:`HandModel.open_configuration`. Limits policy
        ``"raise"`` (:meth:`HandModel.validate_q`): a value outside the DOF limits is an
        error.
    threshold : float
        Contact threshold, metres (GraspIt!'s 0.2 mm).
    near_contact_gap : float, optional
        Select the near-contact configuration as the first trajectory sample whose
        closest link is within this gap (metres) instead of the last sample before the
        first contact.
    max_steps : int
        Iteration cap; DOFs still moving then report ``"max_steps"``.
    record_trajectory : bool
        Sample the joint trajectory (``trajectory*`` fields; ``None`` otherwise).
    trajectory_dt : float
        Trajectory sampling interval in closing-time units (radians for unit velocity).
    merge_contacts : bool
        Merge contact points into patches (``contacts``); raw points in ``raw_contacts``.
    patch_radius : float, optional
        Radius of :func:`~nearcontact.grasp.contacts.merge_patches` (its default if None).
    patch_points : int
        Contacts kept per patch (:func:`~.merging.patch_extremes`): a patch larger than
        :data:`~.constants.PATCH_MIN_EXTENT` is represented by up to this many of its
        extreme points (default 4), a smaller one by its patch point; 1 gives one point
        per patch.
    compliant : bool, optional
        Close parallel jaws compliantly (:mod:`.compliant`, GraspIt!'s PR2 gripper):
        after the rigid closing stops on one finger's contact the hand translates to
        follow that finger while the jaw keeps closing, until the other finger touches.
        ``None`` (default): on exactly for hands with a jaw DOF
        (:func:`~.compliant.jaw_structure`: the built-in PR2, one-DOF mimic-joint URDF
        grippers), off for every other hand; ``True`` / ``False`` force it (``True`` on a
        hand without a jaw DOF raises :class:`~nearcontact.errors.GraspError`). The
        final pose, the hand's shift and the phase's end are reported
        (``T_object_hand``, ``shift``, ``compliant_reason``); ``q``, the contacts and the
        link distances are those at the final pose and configuration, while the
        trajectory and the near-contact configuration (features, paper IV-B.1) are the
        rigid phase's at the pre-closing pose.
    self_collision : bool
        Stop links on contact with other links of the hand as on the object (GraspIt!
        does): links of different fingers, and finger links against the palm (base),
        adjacent links and links of one finger's chain excluded
        (:mod:`.selfcollision`). Self contacts are not contacts (``contacts``, epsilon):
        they are reported as the stop reason ``"self_contact"`` and in ``self_pairs`` /
        ``self_contact`` / ``self_distance``; pairs within the threshold at the start
        are ignored for that grasp (``self_ignored``). ``False`` closes as before (links
        pass through each other). The compliant phase of parallel jaws does not check
        it.

    Returns
    -------
    ClosingResult

    Raises
    ------
    InputShapeError, ConfigurationError, GraspError, InvalidMeshError
        Bad poses, pre-shapes, options or object, naming the offending element.
    """
    T_oh = np.ascontiguousarray(as_transforms(T_object_hand, "T_object_hand"))
    q0 = hand.open_configuration() if q0 is None else q0
    q = hand.validate_q(q0, "raise", name="q0", batch=len(T_oh))
    threshold = _check_options(threshold, near_contact_gap, trajectory_dt)
    jaw = resolve_jaw(hand, compliant)
    c = _Closing(hand, obj, T_oh)
    state, target = _initial_state(hand, c.T_oh, q)
    everything = np.arange(c.B)
    jv0 = coupled_joint_values(c.kin, q, state.frozen, state.fval)
    d0 = c.distances(everything, jv0)
    initial_contact = d0 <= threshold
    initial_collision = (d0 < -threshold).any(axis=1)
    state.t_first[initial_contact.any(axis=1)] = 0.0
    sc = _SelfCheck(c, bool(self_collision), jv0, threshold)
    if c.B:
        drive = _drive(hand, c.hg, target, max_steps, threshold, sc.sg)
        close_kernel(state, drive, c.kin, *c.geometry(), sc.bundle)
    contact_opts = (threshold, merge_contacts, patch_points, patch_radius)
    fin = _Final(c, state, contact_opts)
    if jaw is not None and c.B:
        _compliant_end(c, jaw, state, fin, initial_collision, contact_opts)
    traj, k_near, nc_q, nc_jv = _near_contact(
        c, state, trajectory_dt, record_trajectory, near_contact_gap
    )
    d_self = sc.distances(fin.jv)
    return ClosingResult(
        q=fin.q,
        joint_values=fin.jv,
        contacts=fin.merged,
        raw_contacts=fin.raw,
        link_distance=fin.d,
        stop_reason=state.reason,
        frozen_q=state.frozen_q,
        initial_contact=initial_contact,
        initial_collision=initial_collision,
        initial_distance=d0,
        trajectory=traj[0],
        trajectory_q=traj[1],
        trajectory_t=traj[2],
        t_end=end_times(state.q, state.q_start, np.asarray(hand.dof_velocities, float)),
        t_first_contact=state.t_first,
        near_contact_q=nc_q,
        near_contact_joint_values=nc_jv,
        near_contact_index=k_near,
        n_iterations=int(state.n_iter.max(initial=0)),
        T_object_hand=fin.T_oh,
        shift=fin.shift,
        compliant_reason=fin.phase,
        self_pairs=sc.pairs,
        self_contact=(d_self <= threshold) & ~sc.ignore,
        self_ignored=sc.ignore,
        self_distance=d_self,
    )


def link_distances(hand, obj, T_object_hand, q, *, joint_values=None) -> np.ndarray:
    """Distance of every link of ``hand`` to ``obj``, ``(B, n_links)`` metres.

    Same machinery as :func:`close_hand`: exact (float64 point-triangle distances at the
    link samples, plus the object's sharp features against the link meshes) when the
    link is within the band (~3 mm for the default 2.5 mm TSDF) of the surface, a lower
    bound from the TSDF beyond; ``inf`` for links without geometry; negative when a
    sample is inside the object.

    ``T_object_hand`` (4, 4) or (B, 4, 4); ``q`` (n_dof,) or (B, n_dof) (limits policy
    ``"raise"``), or ``joint_values`` (B, n_joints) instead of ``q`` (then pass
    ``q=None``).
    """
    c = _Closing(hand, obj, np.ascontiguousarray(as_transforms(T_object_hand, "T_object_hand")))
    if joint_values is None:
        qq = hand.validate_q(q, "raise", batch=c.B)
        J = hand.n_joints
        jv = coupled_joint_values(c.kin, qq, np.zeros((c.B, J), bool), np.zeros((c.B, J)))
    else:
        jv = np.asarray(joint_values, dtype=np.float64).reshape(c.B, hand.n_joints)
    return c.distances(np.arange(c.B), jv)
