"""One format-independent hand model: links, a kinematic tree, DOF coupling, batched FK.

Every source (URDF, MJCF, the built-in hands) builds the same :class:`HandModel`;
everything downstream (grids, features, closing) only knows this class.

Model
    * :class:`Link` -- a rigid body with optional collision geometry (a
      :class:`trimesh.Trimesh` in the link frame, metres).
    * :class:`Joint` -- ``revolute``, ``prismatic`` or ``fixed``; connects a parent link to
      a child link. ``origin`` is the transform parent-link frame -> joint frame at joint
      value 0; the child link frame *is* the joint frame moved by the joint value:
      ``T_parent_child = origin @ motion(axis, value)`` where ``motion`` is a rotation
      about ``axis`` by ``value`` radians (revolute) or a translation ``axis * value``
      metres (prismatic).
    * DOFs drive joints by linear coupling (GraspIt!'s rigid DOFs, URDF ``mimic``):
      ``value = multiplier * q[dof] + offset``. A joint with ``dof == -1`` is not driven
      and sits at ``offset`` (fixed joints ignore their value).

Limits policy
    ``q`` (per DOF) is checked against :attr:`HandModel.dof_limits` by
    :meth:`HandModel.validate_q`, the one q validator every entry point of the package
    uses. ``on_limit`` decides what happens to values outside the limits: ``"raise"``
    (:class:`~nearcontact.errors.ConfigurationError` naming the DOFs), ``"clip"``
    (silently) or ``"warn"`` (clip with a :class:`~nearcontact.errors.JointLimitWarning`
    naming the DOFs). Values within ``1e-9`` of a limit are clipped silently in every
    mode. The kinematics methods (:meth:`HandModel.forward_kinematics`,
    :meth:`HandModel.joint_positions`, :meth:`HandModel.grid_points`) warn, or raise with
    ``strict=True``. After the coupling, each joint value is clipped silently to its own
    ``[lower, upper]`` (the joint's mechanical stop; for a consistent model this never
    changes anything). :meth:`HandModel.forward_kinematics_joints` takes raw joint
    values and does not clip.

Kernel arrays
    :attr:`HandModel.kinematic_arrays` is the frozen :class:`KinematicArrays` bundle the
    compiled kernels (this module's FK in :mod:`nearcontact.hands._fk`, the closing loop)
    take; :attr:`HandModel.ancestor_mask` says which joints move which link.

Frames
    The *hand frame* has its origin at the palm centre and ``+z`` the approach direction
    out of the palm (see :mod:`nearcontact.conventions`). ``T_hand_root`` places the root
    link in the hand frame; it is set by every built-in hand and defaults to the identity
    (hand frame = root link frame) for loaded models; set it with
    :meth:`HandModel.with_hand_frame`. Forward kinematics returns ``T_hand_link``.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np

from ..errors import ConfigurationError, HandModelError, InputShapeError
from . import _fk
from ._validation import (
    JOINT_TYPES,
    LIMIT_TOLERANCE,
    ConfigurationInputError,
    check_dofs,
    check_joints,
    check_link_parents,
    check_open_configuration,
    index_links,
    tree_order,
    validate_q_array,
)

__all__ = [
    "JOINT_TYPES",
    "LIMIT_TOLERANCE",
    "ConfigurationInputError",
    "HandModel",
    "Joint",
    "KinematicArrays",
    "Link",
]

#: forward-kinematics backend: "numba" (compiled, parallel over the batch) or "numpy"
#: (one vectorised NumPy pass per joint; the reference the tests compare against).
FK_BACKEND = "numba"


class KinematicArrays(NamedTuple):
    """The arrays of a hand's kinematic tree, as the compiled kernels take them.

    Read-only; joint axis in :attr:`HandModel.joint_names` order, link axis in
    :attr:`HandModel.link_names` order.
    """

    order: np.ndarray  #: (n_joints,) int64 joint indices, parents before children
    parent: np.ndarray  #: (n_joints,) int64 parent link index of each joint
    child: np.ndarray  #: (n_joints,) int64 child link index of each joint
    types: np.ndarray  #: (n_joints,) int64 REVOLUTE=0, PRISMATIC=1, FIXED=2 (hands._fk)
    origins: np.ndarray  #: (n_joints, 4, 4) parent link -> joint frame at value 0
    axes: np.ndarray  #: (n_joints, 3) unit motion axes (joint frame)
    RoK: np.ndarray  #: (n_joints, 3, 3) R_origin @ K (K: cross-product matrix of the axis)
    RoK2: np.ndarray  #: (n_joints, 3, 3) R_origin @ K @ K
    T_root: np.ndarray  #: (4, 4) pose of the root link in the hand frame
    root: int  #: root link index
    n_links: int
    dof: np.ndarray  #: (n_joints,) int64 driving DOF, -1 for fixed / undriven joints
    multiplier: np.ndarray  #: (n_joints,) coupling: value = multiplier * q[dof] + offset
    offset: np.ndarray  #: (n_joints,)
    lower: np.ndarray  #: (n_joints,) joint limits (0 for fixed joints)
    upper: np.ndarray  #: (n_joints,)


def _readonly(a, dtype=np.float64) -> np.ndarray:
    a = np.ascontiguousarray(np.array(a, dtype=dtype, copy=True))
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Link:
    """A rigid body of the hand.

    Attributes
    ----------
    name : str
    mesh : trimesh.Trimesh or None
        Collision geometry in the link frame, metres (``None``: no geometry).
    parent_joint : str or None
        Name of the joint whose child this link is (``None`` for the root). The
        :class:`HandModel` fills it in from the joints when left ``None``.
    material : str or None
        GraspIt! material of the link body (``<material>`` of its body file; one of
        :data:`nearcontact.grasp.materials.MATERIALS`), or ``None``: undeclared. Used by
        the ``auto`` contact model of the epsilon label (:mod:`nearcontact.grasp.contact_model`).
    youngs : float or None
        Young's modulus of the link body, Pa (GraspIt!'s ``<youngs>``): the body is
        elastic and its contacts are soft-finger contacts in the ``auto`` contact model.
    """

    name: str
    mesh: object | None = None
    parent_joint: str | None = None
    material: str | None = None
    youngs: float | None = None

    def __post_init__(self):
        if self.youngs is not None and not (float(self.youngs) > 0 and np.isfinite(self.youngs)):
            raise HandModelError(f"link {self.name!r}: youngs must be > 0 Pa, got {self.youngs!r}")

    def __eq__(self, other):
        if not isinstance(other, Link):
            return NotImplemented
        if self.name != other.name or self.parent_joint != other.parent_joint:
            return False
        if (self.material, self.youngs) != (other.material, other.youngs):
            return False
        if self.mesh is None or other.mesh is None:
            return self.mesh is other.mesh
        return bool(
            np.array_equal(self.mesh.vertices, other.mesh.vertices)
            and np.array_equal(self.mesh.faces, other.mesh.faces)
        )

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class Joint:
    """A joint of the kinematic tree.

    Attributes
    ----------
    name : str
    type : str
        ``'revolute'``, ``'prismatic'`` or ``'fixed'``.
    parent, child : str
        Link names.
    origin : (4, 4) float
        Transform parent-link frame -> joint frame at joint value 0.
    axis : (3,) float
        Unit motion axis in the joint frame (normalised by :class:`HandModel`).
    lower, upper : float
        Joint limits, radians (revolute) or metres (prismatic); may be infinite.
    dof : int
        Index of the driving DOF in ``q``; ``-1`` for fixed / undriven joints.
    multiplier, offset : float
        Coupling: ``value = multiplier * q[dof] + offset`` (``offset`` alone when
        ``dof == -1``), then clipped to ``[lower, upper]``.
    """

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float = 0.0
    upper: float = 0.0
    dof: int = -1
    multiplier: float = 1.0
    offset: float = 0.0

    def __post_init__(self):
        try:
            object.__setattr__(self, "origin", _readonly(self.origin))
            object.__setattr__(self, "axis", _readonly(self.axis))
            object.__setattr__(self, "lower", float(self.lower))
            object.__setattr__(self, "upper", float(self.upper))
            object.__setattr__(self, "dof", int(self.dof))
            object.__setattr__(self, "multiplier", float(self.multiplier))
            object.__setattr__(self, "offset", float(self.offset))
        except (TypeError, ValueError) as exc:
            raise HandModelError(f"joint '{self.name}': non-numeric field ({exc})") from exc

    def __eq__(self, other):
        if not isinstance(other, Joint):
            return NotImplemented
        return (
            (self.name, self.type, self.parent, self.child, self.dof)
            == (other.name, other.type, other.parent, other.child, other.dof)
            and np.array_equal(self.origin, other.origin)
            and np.array_equal(self.axis, other.axis)
            and np.array_equal(
                [self.lower, self.upper, self.multiplier, self.offset],
                [other.lower, other.upper, other.multiplier, other.offset],
            )
        )

    __hash__ = None  # type: ignore[assignment]


class HandModel:
    """A robot hand: links, joints, DOF coupling, grids; batched forward kinematics.

    Parameters
    ----------
    name : str
    links : list of Link
    joints : list of Joint
    dof_names : list of str
        One name per DOF (entry of ``q``).
    dof_limits : (n_dof, 2) float
        ``[lower, upper]`` per DOF (radians or metres).
    dof_velocities : (n_dof,) float, optional
        Closing velocity per DOF, GraspIt! semantics: ``+1`` closes toward the upper limit,
        ``-1`` toward the lower, ``0`` never moves. Default all ``+1``.
    breakaway : (n_dof,) bool, optional
        Barrett-style breakaway per DOF (once the first link driven by the DOF is stopped,
        the links after it keep closing). Default all ``False``.
    T_hand_root : (4, 4) float, optional
        Pose of the root link in the hand frame. Default identity.
    grids : GridSpec, str, Path or list of dict, optional
        Grid specification (see :mod:`nearcontact.hands.grids`); grids are generated and
        projected onto the links once, here.
    source : str, optional
        File path the model was loaded from, or ``'builtin'``.
    open_configuration : (n_dof,) float, optional
        The open (pre-grasp) configuration. Default: per DOF, the limit it opens toward
        (the lower limit for velocity ``+1``, the upper for ``-1``, ``0`` clipped into the
        limits for velocity ``0``).
    grasp_center : (3,) float, optional
        The point (hand frame, metres) that nominal grasps aim at the object
        (:func:`~nearcontact.grasp.sampling.nominal_grasps`: the approach line passes
        through it). Default the hand-frame origin (the palm centre).

    Raises
    ------
    HandModelError
        Listing every problem found (``problems``): no links, duplicate names, a joint
        referencing an unknown link, a link with two parent joints, a kinematic cycle, more
        than one root, lower > upper, a DOF index out of range, a bad origin or axis.
    GridSpecError
        For an invalid grid specification.
    """

    def __init__(
        self,
        name: str,
        links: Sequence[Link],
        joints: Sequence[Joint],
        dof_names: Sequence[str],
        dof_limits,
        dof_velocities=None,
        breakaway=None,
        T_hand_root=None,
        grids=None,
        source: str | None = None,
        open_configuration=None,
        grasp_center=None,
    ):
        self.name = str(name)
        self.source = source
        links = list(links)
        joints = list(joints)
        dof_names = [str(n) for n in dof_names]
        problems: list[str] = []
        center = _grasp_center(grasp_center, self.name)
        limits, vel, brk, T_root = check_dofs(
            dof_names, dof_limits, dof_velocities, breakaway, T_hand_root, problems
        )
        link_index = index_links(links, problems)
        ja = check_joints(joints, link_index, len(dof_names), problems)
        check_link_parents(links, joints, link_index, ja.parent_joint_of, problems)
        order, root = tree_order(links, link_index, ja, problems)
        if problems:
            raise HandModelError(f"invalid hand model '{self.name}'", problems=problems)
        q0, bad_open = check_open_configuration(open_configuration, vel, limits, dof_names)
        if bad_open:
            raise HandModelError(f"invalid hand model '{self.name}'", problems=bad_open)

        self._links = tuple(
            lk
            if lk.parent_joint is not None or i not in ja.parent_joint_of
            else dataclasses.replace(lk, parent_joint=joints[ja.parent_joint_of[i]].name)
            for i, lk in enumerate(links)
        )
        self._joints = tuple(joints)
        self._link_names = tuple(lk.name for lk in links)
        self._link_index = link_index
        self._joint_names = tuple(j.name for j in joints)
        self._dof_names = tuple(dof_names)
        self._dof_limits = _readonly(limits)
        self._dof_velocities = _readonly(vel)
        self._breakaway = _readonly(brk, bool)
        self._T_hand_root = _readonly(T_root)
        self._root = root
        self._order = _readonly(order, np.int64)
        self._types = _readonly(ja.types, np.int64)
        self._origins = _readonly(ja.origins)
        self._axes = _readonly(ja.axes)
        self._parent_idx = _readonly(ja.parent, np.int64)
        self._child_idx = _readonly(ja.child, np.int64)
        moving = [j.type != "fixed" for j in joints]  # fixed joints: no DOF, value 0
        self._jdof = _readonly(
            [j.dof if m else -1 for j, m in zip(joints, moving, strict=True)], np.int64
        )
        self._jmult = _readonly([j.multiplier for j in joints])
        self._joff = _readonly([j.offset for j in joints])
        self._jlower = _readonly(
            [j.lower if m else 0.0 for j, m in zip(joints, moving, strict=True)]
        )
        self._jupper = _readonly(
            [j.upper if m else 0.0 for j, m in zip(joints, moving, strict=True)]
        )
        self._driven = np.flatnonzero(self._jdof >= 0)
        K = np.zeros((len(joints), 3, 3))
        x, y, z = ja.axes[:, 0], ja.axes[:, 1], ja.axes[:, 2]
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -z, y, -x
        K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = z, -y, x
        self._RoK = _readonly(ja.origins[:, :3, :3] @ K)
        self._RoK2 = _readonly(ja.origins[:, :3, :3] @ (K @ K))
        self._ancestors = self._build_ancestor_mask()
        mask = np.zeros((len(dof_names), len(links)), dtype=bool)
        for k in order:  # links moved by each DOF
            p, c = ja.parent[k], ja.child[k]
            mask[:, c] = mask[:, p]
            if self._jdof[k] >= 0 and self._jmult[k] != 0.0:
                mask[self._jdof[k], c] = True
        self._dof_link_mask = _readonly(mask, bool)
        self._q_open = _readonly(q0)
        self._grasp_center = _readonly(center)
        self._kinematic_arrays = None  # built on first use (and again after with_hand_frame)
        # grids (computed once, in the link frame)
        self._grid_spec = None
        self._grids: tuple = ()
        self._grid_stack = None
        if grids is not None:
            self._set_grids(grids)

    def _build_ancestor_mask(self) -> np.ndarray:
        parent_joint = {int(self._child_idx[k]): k for k in range(len(self._joints))}
        U = np.zeros((len(self._joints), len(self._links)), dtype=bool)
        for li in range(len(self._links)):
            cur = li
            while cur in parent_joint:
                k = parent_joint[cur]
                U[k, li] = True
                cur = int(self._parent_idx[k])
        return _readonly(U, bool)

    # ------------------------------------------------------------- kernel arrays
    @property
    def kinematic_arrays(self) -> KinematicArrays:
        """The read-only :class:`KinematicArrays` bundle of the kinematic tree (cached)."""
        if self._kinematic_arrays is None:
            self._kinematic_arrays = KinematicArrays(
                order=self._order,
                parent=self._parent_idx,
                child=self._child_idx,
                types=self._types,
                origins=self._origins,
                axes=self._axes,
                RoK=self._RoK,
                RoK2=self._RoK2,
                T_root=self._T_hand_root,
                root=int(self._root),
                n_links=self.n_links,
                dof=self._jdof,
                multiplier=self._jmult,
                offset=self._joff,
                lower=self._jlower,
                upper=self._jupper,
            )
        return self._kinematic_arrays

    @property
    def ancestor_mask(self) -> np.ndarray:
        """``(n_joints, n_links)`` bool: ``[j, l]`` is True when joint ``j`` is on the path
        from the root to link ``l`` (``l``'s parent joint included), i.e. moves ``l``."""
        return self._ancestors

    def children(self, link) -> list[str]:
        """Names of the links attached to ``link`` (a name or an index) by one joint."""
        li = self.link_index(link) if isinstance(link, str) else int(link)
        if not 0 <= li < self.n_links:
            raise HandModelError(f"hand '{self.name}' has no link index {link}")
        return [
            self._link_names[c]
            for p, c in zip(self._parent_idx, self._child_idx, strict=True)
            if p == li
        ]

    # ------------------------------------------------------------------ basics
    @property
    def n_dof(self) -> int:
        """Number of DOFs (length of ``q``)."""
        return len(self._dof_names)

    @property
    def n_links(self) -> int:
        return len(self._link_names)

    @property
    def n_joints(self) -> int:
        return len(self._joints)

    @property
    def dof_names(self) -> list[str]:
        return list(self._dof_names)

    @property
    def link_names(self) -> list[str]:
        """Link names; the order of the link axis of :meth:`forward_kinematics`."""
        return list(self._link_names)

    @property
    def joint_names(self) -> list[str]:
        """Joint names; the order of the joint axis of :meth:`joint_positions`."""
        return list(self._joint_names)

    @property
    def links(self) -> list[Link]:
        return list(self._links)

    @property
    def joints(self) -> list[Joint]:
        return list(self._joints)

    @property
    def root_link(self) -> str:
        return self._link_names[self._root]

    @property
    def dof_limits(self) -> np.ndarray:
        """``(n_dof, 2)`` float: ``[lower, upper]`` per DOF (read-only)."""
        return self._dof_limits

    @property
    def dof_velocities(self) -> np.ndarray:
        """``(n_dof,)`` float closing velocities (+1 toward upper, -1 toward lower, 0 fixed)."""
        return self._dof_velocities

    @property
    def breakaway(self) -> np.ndarray:
        """``(n_dof,)`` bool: DOFs with Barrett-style breakaway."""
        return self._breakaway

    @property
    def T_hand_root(self) -> np.ndarray:
        """``(4, 4)``: pose of the root link in the hand frame."""
        return self._T_hand_root

    @property
    def dof_link_mask(self) -> np.ndarray:
        """``(n_dof, n_links)`` bool: ``[d, l]`` is True when DOF ``d`` moves link ``l``."""
        return self._dof_link_mask

    def link_index(self, name: str) -> int:
        """Index of link ``name`` in :attr:`link_names`; :class:`HandModelError` if unknown."""
        try:
            return self._link_index[name]
        except KeyError:
            raise HandModelError(
                f"hand '{self.name}' has no link '{name}' (links: {', '.join(self._link_names)})"
            ) from None

    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` in :attr:`joint_names`."""
        try:
            return self._joint_names.index(name)
        except ValueError:
            raise HandModelError(f"hand '{self.name}' has no joint '{name}'") from None

    def open_configuration(self) -> np.ndarray:
        """The open configuration ``(n_dof,)`` (a copy)."""
        return np.array(self._q_open)

    @property
    def grasp_center(self) -> np.ndarray:
        """``(3,)`` hand frame, metres: the point nominal grasps aim at the object
        (default the origin, the palm centre; read-only)."""
        return self._grasp_center

    def with_grasp_center(self, grasp_center) -> HandModel:
        """A copy of this hand with :attr:`grasp_center` ``(3,)`` (hand frame, metres)."""
        new = copy.copy(self)
        new._grasp_center = _readonly(_grasp_center(grasp_center, self.name))
        return new

    def coupling(self) -> list[tuple[str, str, float, float]]:
        """``[(joint, dof, multiplier, offset), ...]`` for every driven joint."""
        return [
            (j.name, self._dof_names[self._jdof[k]], float(self._jmult[k]), float(self._joff[k]))
            for k, j in enumerate(self._joints)
            if self._jdof[k] >= 0
        ]

    # --------------------------------------------------------------- frames
    def with_hand_frame(self, T_hand_root) -> HandModel:
        """A copy of this hand whose root link sits at ``T_hand_root`` ``(4, 4)`` in the hand frame.

        Use it to give a loaded model the hand-frame convention (origin at the palm centre,
        ``+z`` out of the palm). Grids (link frame) are shared, not recomputed.
        """
        T = np.asarray(T_hand_root, dtype=np.float64)
        from ..conventions import as_transforms

        try:
            as_transforms(T, "T_hand_root")
        except InputShapeError as exc:
            raise HandModelError(f"hand '{self.name}': {exc}") from None
        if T.shape != (4, 4):
            raise HandModelError(f"hand '{self.name}': T_hand_root must be (4, 4)")
        new = copy.copy(self)
        new._T_hand_root = _readonly(T)
        new._kinematic_arrays = None
        return new

    def with_grids(self, grids) -> HandModel:
        """A copy of this hand with grids built from ``grids`` (spec, path or list of dicts)."""
        new = copy.copy(self)
        new._set_grids(grids)
        return new

    # --------------------------------------------------------------- q handling
    def validate_q(
        self, q, on_limit: str = "raise", *, name: str = "q", batch: int | None = None
    ) -> np.ndarray:
        """Validate DOF values ``q``; a new C-contiguous ``(B, n_dof)`` float64 array.

        Parameters
        ----------
        q : (n_dof,) or (B, n_dof) array_like
            DOF values (radians / metres).
        on_limit : {"raise", "clip", "warn"}
            Values farther than ``1e-9`` outside :attr:`dof_limits`: raise a
            :class:`~nearcontact.errors.ConfigurationError` naming the DOFs, clip
            silently, or clip with a :class:`~nearcontact.errors.JointLimitWarning`.
            Values within ``1e-9`` are clipped silently in every mode.
        name : str
            What ``q`` is called in messages (``"q0"``, ...).
        batch : int, optional
            Expected number of rows: one configuration is repeated to ``batch`` rows,
            any other count is refused.

        Raises
        ------
        ConfigurationInputError
            (a ``ConfigurationError`` and an ``InputShapeError``) for non-numeric input,
            a wrong shape or NaN/inf values.
        ConfigurationError
            For values outside the limits with ``on_limit="raise"``.
        """
        return validate_q_array(
            q,
            hand_name=self.name,
            dof_names=self._dof_names,
            limits=self._dof_limits,
            on_limit=on_limit,
            name=name,
            batch=batch,
            stacklevel=4,
        )

    def _check_q(self, q, strict: bool = False) -> np.ndarray:
        # the kinematics methods' policy: warn, or raise with strict=True
        return validate_q_array(
            q,
            hand_name=self.name,
            dof_names=self._dof_names,
            limits=self._dof_limits,
            on_limit="raise" if strict else "warn",
            stacklevel=4,
        )

    def joint_positions(self, q, strict: bool = False) -> np.ndarray:
        """Joint values ``(B, n_joints)`` (order :attr:`joint_names`) for ``q``.

        ``q`` : ``(n_dof,)`` or ``(B, n_dof)``. Coupling applied, limits per the module's
        limits policy (``strict=True`` raises instead of clipping). Fixed joints are 0.
        """
        qq = self._check_q(q, strict=strict)
        return self._joint_positions_unchecked(qq)

    def _joint_positions_unchecked(self, qq: np.ndarray) -> np.ndarray:
        B = qq.shape[0]
        jv = np.broadcast_to(self._joff, (B, self.n_joints)).copy()
        d = self._driven
        if len(d):
            jv[:, d] = qq[:, self._jdof[d]] * self._jmult[d] + self._joff[d]
        np.clip(jv, self._jlower, self._jupper, out=jv)
        return jv

    def joint_values(self, q, strict: bool = False) -> dict:
        """``{joint name: value}`` with coupling applied.

        Values are floats for ``q`` of shape ``(n_dof,)`` and ``(B,)`` arrays for ``(B, n_dof)``.
        """
        jv = self.joint_positions(q, strict=strict)
        single = np.ndim(q) == 1
        return {
            name: (float(jv[0, k]) if single else jv[:, k].copy())
            for k, name in enumerate(self._joint_names)
        }

    # --------------------------------------------------------------- kinematics
    def forward_kinematics_joints(self, joint_values) -> np.ndarray:
        """Link poses ``T_hand_link`` ``(B, n_links, 4, 4)`` from raw joint values.

        ``joint_values`` : ``(n_joints,)`` or ``(B, n_joints)`` (order :attr:`joint_names`),
        radians / metres, not clipped. One vectorised pass over the batch per joint.
        """
        jv = np.asarray(joint_values, dtype=np.float64)
        if jv.ndim == 1:
            jv = jv[None]
        if jv.ndim != 2 or jv.shape[1] != self.n_joints:
            raise ConfigurationError(
                f"joint values for hand '{self.name}' must have shape ({self.n_joints},) or "
                f"(B, {self.n_joints}), got {np.shape(joint_values)}"
            )
        if not np.all(np.isfinite(jv)):
            raise ConfigurationError(f"joint values for hand '{self.name}' contain NaN/inf")
        return self._fk(jv)

    def _fk(self, jv: np.ndarray) -> np.ndarray:
        if FK_BACKEND == "numba":
            return self._fk_numba(jv)
        return self._fk_numpy(jv)

    def _fk_numba(self, jv: np.ndarray) -> np.ndarray:
        out = np.empty((jv.shape[0], self.n_links, 4, 4))
        kernel = _fk.fk_batch_serial if jv.shape[0] < _fk.SERIAL_BELOW else _fk.fk_batch
        kernel(np.ascontiguousarray(jv, dtype=np.float64), self.kinematic_arrays, out)
        return out

    def _fk_numpy(self, jv: np.ndarray) -> np.ndarray:
        return _fk.fk_numpy(jv, self.kinematic_arrays)

    def forward_kinematics(self, q, strict: bool = False) -> np.ndarray:
        """Link poses in the hand frame, ``T_hand_link`` ``(B, n_links, 4, 4)``.

        ``q`` : ``(n_dof,)`` (giving ``B = 1``) or ``(B, n_dof)``; limits per the module's
        policy. Link order is :attr:`link_names`.
        """
        qq = self._check_q(q, strict=strict)
        return self._fk(self._joint_positions_unchecked(qq))

    # --------------------------------------------------------------- span
    def fingertip_links(self) -> list[str]:
        """Links whose mesh vertices are the fingertip points used by :attr:`span`.

        For each leaf link (a link with no child joint) the nearest link on its path to the
        root, itself included and the root excluded, that has a mesh.
        """
        has_child = set(int(self._parent_idx[k]) for k in range(self.n_joints))
        parent_of = {int(self._child_idx[k]): int(self._parent_idx[k]) for k in self._order}
        tips = []
        for i in range(self.n_links):
            if i in has_child or i == self._root:
                continue
            li = i
            while li != self._root and self._links[li].mesh is None:
                li = parent_of[li]
            if li != self._root and li not in tips:
                tips.append(li)
        return [self._link_names[i] for i in tips]

    @cached_property
    def span(self) -> float:
        """Largest distance (metres) between fingertip points over the open configuration.

        Fingertip points are the mesh vertices of :meth:`fingertip_links` posed at
        :meth:`open_configuration`; 0 when the hand has no such link.
        """
        tips = [self._link_index[n] for n in self.fingertip_links()]
        if not tips:
            return 0.0
        T = self._fk(self._joint_positions_unchecked(self._q_open[None]))[0]
        pts = []
        for li in tips:
            v = np.asarray(self._links[li].mesh.vertices, dtype=np.float64)
            pts.append(v @ T[li, :3, :3].T + T[li, :3, 3])
        P = np.concatenate(pts)
        return _diameter(P)

    # --------------------------------------------------------------- grids
    def _set_grids(self, grids) -> None:
        from .grids import GridSpec, build_grids

        spec = GridSpec.load(grids)
        self._grid_spec = spec
        self._grids = tuple(build_grids(spec, self._link_names, [lk.mesh for lk in self._links]))
        self._grid_stack = None

    @property
    def grid_point_stack(self) -> np.ndarray:
        """``(G, H*W, 3)`` float64 read-only: the grid points (link frame), one row of
        points per grid in :attr:`grids` order (built once; for the feature kernels)."""
        if self._grid_stack is None:
            if not self._grids:
                raise HandModelError(f"hand '{self.name}' has no grids (give a grid spec)")
            stack = np.stack([np.asarray(g.points, np.float64).reshape(-1, 3) for g in self._grids])
            self._grid_stack = _readonly(stack)
        return self._grid_stack

    @property
    def grids(self) -> list:
        """The hand's grids (:class:`nearcontact.hands.grids.Grid`, link frame), spec order."""
        return list(self._grids)

    @property
    def grid_spec(self):
        """The :class:`~nearcontact.hands.grids.GridSpec` the grids were built from, or None."""
        return self._grid_spec

    @property
    def grid_valid(self) -> np.ndarray:
        """``(G, H, W)`` bool: False where a point's projection missed (``on_miss='flag'``)."""
        if not self._grids:
            return np.zeros((0, 0, 0), bool)
        return np.stack([g.valid for g in self._grids])

    def grid_points(self, T_object_hand, q, strict: bool = False):
        """Grid points and outward normals in the object frame.

        Parameters
        ----------
        T_object_hand : (4, 4) or (B, 4, 4) float
            Hand pose(s) in the object frame.
        q : (n_dof,) or (B, n_dof) float
            Configuration(s). A batch of 1 on either side broadcasts against the other.

        Returns
        -------
        points, normals : (B, G, H, W, 3) float64
            Object frame, metres; normals are unit.
        """
        from ..conventions import as_transforms

        if not self._grids:
            raise HandModelError(f"hand '{self.name}' has no grids (give a grid spec)")
        try:
            T = as_transforms(T_object_hand, "T_object_hand")
        except InputShapeError as exc:
            raise ConfigurationError(str(exc)) from None
        qq = self._check_q(q, strict=strict)
        Bt, Bq = T.shape[0], qq.shape[0]
        if Bt != Bq and 1 not in (Bt, Bq):
            raise ConfigurationError(
                f"batch sizes of T_object_hand ({Bt}) and q ({Bq}) do not broadcast"
            )
        B = max(Bt, Bq)
        shapes = {g.points.shape[:2] for g in self._grids}
        if len(shapes) != 1:
            raise HandModelError(f"hand '{self.name}': grids have different resolutions {shapes}")
        H, W = shapes.pop()
        li = np.array([g.link_index for g in self._grids])
        Tl = self._fk(self._joint_positions_unchecked(qq))[:, li]  # (Bq, G, 4, 4)
        To = np.matmul(T[:, None], Tl)  # (B, G, 4, 4)
        P = np.stack([g.points for g in self._grids]).reshape(len(li), H * W, 3)
        N = np.stack([g.normals for g in self._grids]).reshape(len(li), H * W, 3)
        R = To[:, :, :3, :3]
        pts = np.einsum("bgij,gnj->bgni", R, P) + To[:, :, None, :3, 3]
        nrm = np.einsum("bgij,gnj->bgni", R, N)
        G = len(li)
        return (
            np.broadcast_to(pts, (B, G, H * W, 3)).reshape(B, G, H, W, 3),
            np.broadcast_to(nrm, (B, G, H * W, 3)).reshape(B, G, H, W, 3),
        )

    # --------------------------------------------------------------- summary
    def describe(self) -> str:
        """A multi-line human-readable summary: DOFs, couplings, links, grids, span."""
        lines = [f"hand '{self.name}' (source: {self.source or 'unknown'})"]
        lines.append(
            f"  {self.n_dof} DOF, {self.n_joints} joints, {self.n_links} links, "
            f"root '{self.root_link}', span {self.span:.4f} m"
        )
        if self._grasp_center.any():
            lines.append(
                f"  grasp centre {np.round(self._grasp_center, 6).tolist()} m (hand frame)"
            )
        lines.append("  DOFs (name: lower..upper, velocity, breakaway, open):")
        for i, dn in enumerate(self._dof_names):
            lo, hi = self._dof_limits[i]
            lines.append(
                f"    [{i}] {dn}: {lo:.6g}..{hi:.6g}, v={self._dof_velocities[i]:+g}, "
                f"breakaway={bool(self._breakaway[i])}, open={self._q_open[i]:.6g}"
            )
        lines.append("  joints (name type parent -> child: coupling, limits):")
        for k, j in enumerate(self._joints):
            if j.type == "fixed":
                cpl = "fixed"
            elif self._jdof[k] < 0:
                cpl = f"undriven at {self._joff[k]:.6g}"
            else:
                cpl = (
                    f"{self._jmult[k]:.6g} * {self._dof_names[self._jdof[k]]} + "
                    f"{self._joff[k]:.6g}, [{j.lower:.6g}, {j.upper:.6g}]"
                )
            lines.append(f"    {j.name} {j.type} {j.parent} -> {j.child}: {cpl}")
        lines.append("  links:")
        for lk in self._links:
            if lk.mesh is None:
                geo = "no geometry"
            else:
                ext = np.ptp(np.asarray(lk.mesh.vertices), axis=0) if len(lk.mesh.vertices) else 0
                geo = (
                    f"{len(lk.mesh.vertices)} vertices, {len(lk.mesh.faces)} faces, "
                    f"extent {np.round(ext, 4).tolist()} m"
                )
            lines.append(f"    {lk.name}: {geo}")
        lines.append(f"  grids ({len(self._grids)}):")
        for g in self._grids:
            H, W = g.points.shape[:2]
            miss = int((~g.valid).sum())
            lines.append(
                f"    {g.name} on '{g.link}': {H}x{W}, {g.width:.4f} x {g.height:.4f} m"
                + (f", {miss} missed" if miss else "")
            )
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (
            f"HandModel(name={self.name!r}, n_dof={self.n_dof}, n_links={self.n_links}, "
            f"n_grids={len(self._grids)})"
        )


def _grasp_center(c, name: str) -> np.ndarray:
    """``c`` as a finite ``(3,)`` float array (zeros for ``None``), else HandModelError."""
    if c is None:
        return np.zeros(3)
    try:
        a = np.asarray(c, dtype=np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != (3,) or not np.isfinite(a).all():
        raise HandModelError(
            f"hand '{name}': grasp_center must be 3 finite numbers (hand frame, metres), got {c!r}"
        )
    return a


def _diameter(P: np.ndarray) -> float:
    """Largest pairwise distance among points ``(n, 3)`` (through the convex hull)."""
    if len(P) < 2:
        return 0.0
    if len(P) > 64:
        try:
            from scipy.spatial import ConvexHull

            P = P[ConvexHull(P).vertices]
        except Exception:  # degenerate (coplanar) sets: fall back to all points
            pass
    if len(P) > 4000:
        P = P[np.random.default_rng(0).choice(len(P), 4000, replace=False)]
    from scipy.spatial.distance import pdist

    return float(pdist(P).max())
