"""The outcome of :func:`~nearcontact.grasp.closing.close_hand`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .constants import PHASE_REASONS, STOP_REASONS


@dataclass
class ClosingResult:
    """Outcome of :func:`close_hand` for ``B`` grasps.

    Attributes
    ----------
    q : (B, n_dof) float
        Final DOF values (after the compliant phase, if it ran).
    joint_values : (B, n_joints) float
        Final joint values (``hand.joint_names`` order); with breakaway these differ from
        the coupling of ``q`` for the frozen joints.
    contacts : list of B :class:`~nearcontact.grasp.contacts.Contacts`
        Contacts in the object frame (points on the object surface, normals into the
        object, link indices, gaps), merged into patches unless ``merge_contacts=False``.
    raw_contacts : list of B Contacts
        The unmerged contact points (link samples and object features within the
        threshold).
    link_distance : (B, n_links) float
        Final distance of each link to the object, metres (exact at the link samples when
        below the band, a lower bound beyond; ``inf`` for links without geometry).
    stop_reason : (B, n_dof) int8
        Why each DOF stopped, an index into :data:`STOP_REASONS` (``"contact"`` with the
        object, ``"self_contact"`` with another link of the hand only, ``"limit"``,
        ``"static"`` for velocity 0, ``"max_steps"`` if still moving).
    frozen_q : (B, n_joints) float
        DOF value at which each joint froze by breakaway (NaN if it never froze).
    initial_contact : (B, n_links) bool
        Links within the threshold at the start.
    initial_collision : (B,) bool
        Some link started deeper than the threshold inside the object.
    initial_distance : (B, n_links) float
        Link distances at the start.
    trajectory : (B, T, n_joints) float
        Joint values sampled every ``trajectory_dt`` of closing time from the start
        (rows after a grasp's end repeat its final values).
    trajectory_q : (B, T, n_dof) float
        DOF values at the same samples.
    trajectory_t : (T,) float
        Sample times (units: DOF units / velocity, e.g. radians for ``|v| = 1``).
    t_end : (B,) float
        Time at which each grasp's last DOF stopped.
    t_first_contact : (B,) float
        Time of the first contact (``inf`` if none; 0 for an initial contact): the
        closing time at which a link was first found within the threshold (the DOF then
        stops or breaks away). The link crossed the threshold during the last
        advancement step before, so a sample just before this time may already be
        within the threshold (but never at or inside the surface).
    near_contact_q, near_contact_joint_values : (B, n_dof), (B, n_joints) float
        The configuration used for features (paper IV-B.1): the last trajectory sample
        strictly before the first contact (``q0`` when the contact is at the start), or
        with ``near_contact_gap=g`` the first sample whose closest link is within ``g``.
    near_contact_index : (B,) int
        Trajectory sample index of the near-contact configuration.
    n_iterations : int
        Advancement iterations run (rigid phase).
    T_object_hand : (B, 4, 4) float
        Final hand poses (object frame): the given poses, translated by ``shift`` where
        the compliant phase ran. ``q``, ``joint_values``, ``contacts``, ``raw_contacts``
        and ``link_distance`` are those at this pose; the trajectory, ``t_end``,
        ``t_first_contact`` and the near-contact configuration are the rigid phase's,
        at the given pose.
    shift : (B, 3) float
        Translation of the hand by the compliant phase, metres, in the hand frame of the
        given pose (``T_object_hand = T_given @ translate(shift)``); zeros where it did
        not run.
    compliant_reason : (B,) int8
        Why the compliant phase ended, an index into
        :data:`~nearcontact.grasp.closing.constants.PHASE_REASONS` (``"none"``: it did
        not run: compliance off, or no finger / both fingers touched after the rigid
        phase, or an initial collision).
    self_pairs : (NP, 2) int64
        The link pairs checked for hand self-collision (``hand.link_names`` indices,
        :func:`~nearcontact.grasp.closing.selfcollision.self_pairs`); ``(0, 2)`` with
        ``self_collision=False``.
    self_contact : (B, NP) bool
        Pairs within the threshold at the end (not ignored): the links that stopped on
        each other. A DOF stopped by such a touch only reports ``"self_contact"``.
    self_ignored : (B, NP) bool
        Pairs within the threshold at the start (touching or interpenetrating meshes),
        not checked in that grasp.
    self_distance : (B, NP) float
        Final pair distances, metres (exact at both links' samples within the band,
        a lower bound beyond; negative where an ignored pair interpenetrates).
    """

    q: np.ndarray
    joint_values: np.ndarray
    contacts: list
    raw_contacts: list
    link_distance: np.ndarray
    stop_reason: np.ndarray
    frozen_q: np.ndarray
    initial_contact: np.ndarray
    initial_collision: np.ndarray
    initial_distance: np.ndarray
    trajectory: np.ndarray | None
    trajectory_q: np.ndarray | None
    trajectory_t: np.ndarray | None
    t_end: np.ndarray
    t_first_contact: np.ndarray
    near_contact_q: np.ndarray
    near_contact_joint_values: np.ndarray
    near_contact_index: np.ndarray
    n_iterations: int
    T_object_hand: np.ndarray = field(repr=False, default=None)
    shift: np.ndarray = field(repr=False, default=None)
    compliant_reason: np.ndarray = field(repr=False, default=None)
    self_pairs: np.ndarray = field(repr=False, default=None)
    self_contact: np.ndarray = field(repr=False, default=None)
    self_ignored: np.ndarray = field(repr=False, default=None)
    self_distance: np.ndarray = field(repr=False, default=None)

    @property
    def stopped(self) -> np.ndarray:
        """``(B, n_dof)`` str: the stop reason names."""
        return np.asarray(STOP_REASONS, dtype=object)[self.stop_reason]

    @property
    def compliant_stopped(self) -> np.ndarray:
        """``(B,)`` str: the compliant phase's end reason names (``"none"`` if it did not
        run)."""
        return np.asarray(PHASE_REASONS, dtype=object)[self.compliant_reason]

    def __len__(self) -> int:
        return len(self.q)
