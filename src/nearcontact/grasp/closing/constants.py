"""Named constants of the closing: stop reasons, cluster flags and the tunable parameters
of the method (see the package docstring for what each one bounds)."""

from __future__ import annotations

#: Reasons a DOF stopped (``ClosingResult.stop_reason`` codes index this tuple).
#: ``"contact"`` is a contact with the object, ``"self_contact"`` one with another link of
#: the hand only (:mod:`.selfcollision`).
STOP_REASONS = ("max_steps", "contact", "limit", "static", "self_contact")
#: codes of :data:`STOP_REASONS`
STOP_MAX_STEPS, STOP_CONTACT, STOP_LIMIT, STOP_STATIC, STOP_SELF_CONTACT = 0, 1, 2, 3, 4

#: cluster flags of the distance search: its value is final, or some of its points may
#: be within the band and still need an exact distance
CLUSTER_FINAL, CLUSTER_PENDING = 0, 1

SAMPLE_SPACING = 0.003  #: target spacing of the random link surface samples (m)
EDGE_SPACING = 0.002  #: spacing of the samples along sharp edges (m)
CLUSTER_SIZE = 8  #: link samples per bounding-sphere cluster
GROUP_SIZE = 8  #: clusters per group of the best-first link distance search
MIN_LINK_SAMPLES = 200  #: random surface samples per link: at least
MAX_LINK_SAMPLES = 1000  #: and at most
BAND_MARGIN = 0.001  #: band = eps + BAND_MARGIN (m)
SAMPLE_SEED = 20240611  #: seed of the link surface sampling (deterministic)
PATCH_MIN_EXTENT = 0.002  #: patches smaller than this (m) stay one contact
SKIP_FACTOR = 2.0  #: far clusters allowing a step >= this x the last one are not re-evaluated
LIMIT_REACHED = 1e-12  #: a DOF this close to its target limit has reached it

#: Why the compliant phase of a grasp ended (``ClosingResult.compliant_reason`` codes
#: index this tuple; see :mod:`.compliant`).
PHASE_REASONS = ("none", "contact", "blocked", "limit", "anchor", "max_steps")
#: codes of :data:`PHASE_REASONS`
PHASE_NONE, PHASE_CONTACT, PHASE_BLOCKED, PHASE_LIMIT, PHASE_ANCHOR, PHASE_MAX_STEPS = range(6)
STEP_SAFETY = 0.8  #: fraction of the compliant phase's conservative step taken
COMPLIANT_MIN_STEP = 1e-7  #: smallest compliant step (DOF units)
COMPLIANT_MAX_STEPS = 200  #: iteration cap of the compliant phase
