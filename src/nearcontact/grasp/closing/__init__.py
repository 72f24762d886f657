"""GraspIt!-style auto-grasp: close a hand on an object, batched over many grasps.

Semantics (GraspIt! ``Hand::autoGrasp``)
    From the pre-shape ``q0`` every DOF with a non-zero closing velocity
    (:attr:`HandModel.dof_velocities`) moves at that velocity toward the limit it closes
    to (upper for ``v > 0``, lower for ``v < 0``); all DOFs share one clock, so DOFs
    with equal ``|v|`` move at equal speeds. A DOF stops when a link it currently moves
    touches the object (distance <= ``threshold``, GraspIt!'s ``Contact::THRESHOLD``,
    0.2 mm by default) or when it reaches its limit; the others keep going. Links
    never move deeper than the threshold into the object.

    Breakaway (``hand.breakaway[d]``, the Barrett fingers): when a link moved by DOF
    ``d`` touches while ``d`` still drives joints *after* that link (the distal joint of
    a Barrett finger when the proximal link touches), the joints of ``d`` between the
    root and that link freeze at their current values and ``d`` keeps closing the
    remaining joints, which therefore leave the coupling ``value = a q + b`` (reported
    in :attr:`ClosingResult.joint_values`). When the touching link is moved by the last
    driven joints of ``d`` (or ``d`` has no breakaway) the DOF stops.

    Links that no closing DOF moves (the palm, the Barrett knuckles with the spread DOF
    at velocity 0) never stop anything; their contacts at the start are reported
    (:attr:`ClosingResult.initial_contact`) and enter the contacts. A link that starts
    deeper than the threshold inside the object flags
    :attr:`ClosingResult.initial_collision` (GraspIt! would refuse such a pose); its
    DOFs stop at once.

Method: conservative advancement, exact to the threshold
    * **Samples.** Each link's collision mesh is represented by points on its surface:
      its vertices, points every ``EDGE_SPACING`` along its sharp edges (dihedral angle
      > 30 deg) and a seeded uniform surface sample (one point per ~``SAMPLE_SPACING``
      squared of area, 200..1000 per link). Points are grouped into spatially compact
      clusters of ``CLUSTER_SIZE`` (Morton order) with a bounding sphere each.
    * **Distances.** A point's distance to the object is bounded from below by the
      object's TSDF: since the voxel values are exact and the signed distance is
      1-Lipschitz, both the trilinear interpolant minus ``eps = sqrt(3)/2 * voxel_size``
      and each corner's cone bound ``d(corner) - |p - corner|`` are lower bounds (the
      larger is used; the cone bound is within ``0.37 voxel`` of the truth near a flat
      surface). Inside a band of ``band = eps + 1 mm`` around the surface the distance
      is computed **exactly** against the mesh: a uniform grid (1 mm cells or coarser for large
      objects) holds, per cell near the surface, the few triangles that can be closest
      to any point of the cell (those within ``D(centre) + 2 r`` of the cell centre,
      ``r`` the half cell diagonal), so a query tests a handful of triangles; the sign
      comes from the angle-weighted pseudo-normal of the closest feature. Clusters
      whose bounding sphere is beyond the band are bounded by their centre's distance
      minus their radius, without touching their points.
    * **Guard against object features between link samples.** The object's sharp
      features (vertices with angle defect > 0.2 rad or on sharp edges, and points every
      ``EDGE_SPACING`` along sharp edges: cube edges and corners, cylinder rims, cone
      apex) are checked exactly against each nearby link mesh (the same exact grid
      built on the link mesh); a link's distance is the minimum of its samples'
      distances and the features' distances.
    * **Steps.** Per cluster a speed bound ``V`` (metres per unit time) is summed over
      the moving joints upstream of it: ``|a_j| |v_dof|`` times the cluster's largest
      distance from the joint axis (parent joint; exact) or from the joint origin
      bounded by the chain lengths (joints further up). DOFs that share links form one
      group and advance by the same time step, the smallest ``(d - threshold / 2) / V``
      over the clusters they move (clamped to the DOF limits), so no sample crosses
      ``threshold / 2`` in a step; a DOF stops when a link it moves is within
      ``threshold``. When a link is farther than ``band`` plus its sample spacing the
      bound also subtracts the spacing, so nothing between samples can cross.
    * **Work saved without changing the bounds' validity.** Exact distances are
      computed lazily, cluster by cluster in increasing order of their bound, only for
      clusters that may touch (bound <= ``threshold``) or whose bound would allow a
      smaller step than the clusters already exact: the step and the contact decisions
      are those of computing every exact distance. A cluster farther than ``band`` plus
      the spacing keeps its last value minus a bound on how far it moved since (its
      speed bound times the steps taken, still a lower bound) while that value allows
      a step of at least :data:`SKIP_FACTOR` times the previous one, and is re-evaluated
      otherwise; the step can then grow by at most that factor per iteration.
    * **Contacts.** At the end every link within the threshold reports each of its
      samples within the threshold (exact closest point on the object, normal into
      the object: the unit vector from the link point to the closest point, or minus
      the face normal when touching) and each object feature within the threshold of
      the link (point = the feature, normal = the link's push direction), merged into
      patches by the rule of :func:`nearcontact.grasp.contacts.merge_patches` unless
      ``merge_contacts=False`` (the raw points are kept in ``raw_contacts``).

Tolerance
    Final link distances are exact (float64 point-triangle distances) at the sample
    points and object features: every stopped link is within ``(0, threshold]`` at
    its samples. Between samples the link surface can come closer than the samples
    say only by the sagitta of the object's curvature over the sample spacing,
    ``s^2 / (8 R)`` (0.06 mm for a 3 mm spacing on a 20 mm radius), which is below
    ``threshold / 2`` for the shape library.

Limits
    Objects are fixed
    (no push, as in the paper). Smooth object bulges narrower than the link sample
    spacing are not guarded. Object features deeper than ``band`` inside a link at the
    start are not seen by the guard (only by the link samples). ``near_contact_gap``
    beyond ``band`` is judged on TSDF lower bounds (within ``eps``).

Modules
    * :mod:`.api` -- :func:`close_hand`, :func:`link_distances` (argument checks, the
      calls of the kernels, the result);
    * :mod:`.samples` -- link samples, clusters and groups, speed bounds, DOF groups,
      the links' exact grids (:class:`~.samples.HandSamples`, cached per hand);
    * :mod:`.bounds` -- the object's arrays (:class:`~.bounds.ObjectArrays`, cached per
      prepared object), point and cluster bounds, :func:`~.bounds.link_step` (distance
      and safe step) and :func:`~.bounds.link_distance` (best-first distance);
    * :mod:`.advance` -- the advancement loop (:func:`~.advance.close_kernel`) over the
      bundles :class:`~.advance.ClosingState` and :class:`~.advance.Drive`;
    * :mod:`.selfcollision` -- hand self-collision: link pairs, pair distances, safe steps;
    * :mod:`.merging` -- contact rows, patch merging and extreme points;
    * :mod:`.trajectory` -- closing times, trajectory, near-contact configuration;
    * :mod:`.compliant` -- the compliant phase of parallel jaws (jaw detection, the
      conservative hand translation);
    * :mod:`.result` -- :class:`ClosingResult`; :mod:`.constants` -- stop reasons, flags
      and the method's parameters.

    The exact mesh distance, sharp features and TSDF bounds are
    :mod:`nearcontact.geometry.exact`; the forward kinematics of one configuration is
    :func:`nearcontact.hands._fk.fk_one` over :attr:`HandModel.kinematic_arrays`.
    Every kernel takes flat namedtuple bundles, at most 12 parameters.

Numba and bundles
    Numba passes a namedtuple of arrays like a struct, at no cost, with two limits
    (numba 0.6x): a bundle nested in a bundle cannot cross a ``prange``, and an element
    written *directly in a prange body* through a bundle field (``bundle.a[i] = x``,
    also from a helper inlined with ``inline="always"``) is lost. Kernels therefore
    unpack the arrays they write in the loop body (``counts = out.counts`` before the
    ``prange``) and leave the other writes to the non-inlined functions they call, where
    writes through bundles work.

Compliant closing of parallel jaws (:mod:`.compliant`)
    With ``compliant`` on (the default for hands with a jaw DOF: the built-in PR2,
    one-DOF mimic-joint URDF grippers) a second phase follows the rigid one: when only
    one finger touches, the hand translates to follow it while the jaw keeps closing
    (GraspIt!'s ``Pr2Gripper2010::compliantClose``), conservatively, until the other
    finger touches. The result's ``T_object_hand`` / ``shift`` / ``compliant_reason``
    report the pose change; ``q``, contacts and link distances are those at the end;
    the trajectory and the near-contact configuration stay the rigid phase's.

Hand self-collision (:mod:`.selfcollision`)
    With ``self_collision`` on (the default, as GraspIt!) links of different fingers and
    finger links against the palm stop on each other as on the object (adjacent links
    and links of one finger's chain excluded; pairs within the threshold at the
    pre-shape ignored for that grasp). Self contacts stop DOFs with the reason
    ``"self_contact"`` and are reported in ``self_pairs`` / ``self_contact`` /
    ``self_distance``, not in the contacts; the DOF groups that a pair joins share one
    clock. ``self_collision=False`` is the closing without it, bit for bit.
"""

from .api import close_hand, link_distances
from .compliant import jaw_structure
from .constants import PHASE_REASONS, STOP_REASONS
from .result import ClosingResult

__all__ = [
    "ClosingResult",
    "close_hand",
    "jaw_structure",
    "link_distances",
    "PHASE_REASONS",
    "STOP_REASONS",
]
