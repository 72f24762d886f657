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
    ``q`` (per DOF) is checked against :attr:`HandModel.dof_limits`. Values outside are
    clipped to the limits with a :class:`~nearcontact.errors.JointLimitWarning` naming the
    DOFs, or refused with :class:`~nearcontact.errors.ConfigurationError` when
    ``strict=True``. Values within ``1e-9`` of a limit are clipped silently. After the
    coupling, each joint value is clipped silently to its own ``[lower, upper]`` (the
    joint's mechanical stop; for a consistent model this never changes anything).
    :meth:`HandModel.forward_kinematics_joints` takes raw joint values and does not clip.

Frames
    The *hand frame* has its origin at the palm centre and ``+z`` the approach direction
    out of the palm (see :mod:`nearcontact.conventions`). ``T_hand_root`` places the root
    link in the hand frame; it is set by every built-in hand and defaults to the identity
    (hand frame = root link frame) for loaded models; set it with
    :meth:`HandModel.with_hand_frame`. Forward kinematics returns ``T_hand_link``.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit, prange

from ..errors import ConfigurationError, HandModelError, InputShapeError, JointLimitWarning

JOINT_TYPES = ("revolute", "prismatic", "fixed")
_REVOLUTE, _PRISMATIC, _FIXED = 0, 1, 2
_TYPE_CODE = {"revolute": _REVOLUTE, "prismatic": _PRISMATIC, "fixed": _FIXED}
#: forward-kinematics backend: "numba" (compiled, parallel over the batch) or "numpy"
#: (one vectorised NumPy pass per joint; the reference the tests compare against).
FK_BACKEND = "numba"
#: q values this close outside a DOF limit are clipped without a warning.
LIMIT_TOLERANCE = 1e-9


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64, copy=True)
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
    """

    name: str
    mesh: object | None = None
    parent_joint: str | None = None

    def __eq__(self, other):
        if not isinstance(other, Link):
            return NotImplemented
        if self.name != other.name or self.parent_joint != other.parent_joint:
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
    ):
        self.name = str(name)
        self.source = source
        links = list(links)
        joints = list(joints)
        dof_names = [str(n) for n in dof_names]
        n_dof = len(dof_names)
        problems: list[str] = []

        # ---- DOFs ------------------------------------------------------------
        limits = np.asarray(dof_limits, dtype=np.float64)
        if n_dof == 0 and limits.size == 0:
            limits = np.zeros((0, 2))
        if limits.shape != (n_dof, 2):
            problems.append(f"dof_limits must have shape ({n_dof}, 2), got {limits.shape}")
            limits = np.zeros((n_dof, 2))
        for i, dn in enumerate(dof_names):
            lo, hi = limits[i]
            if np.isnan(lo) or np.isnan(hi):
                problems.append(f"DOF '{dn}': limit is NaN")
            elif lo > hi:
                problems.append(f"DOF '{dn}': lower limit {lo:g} > upper limit {hi:g}")
        if len(set(dof_names)) != n_dof:
            dups = sorted({d for d in dof_names if dof_names.count(d) > 1})
            problems.append(f"duplicate DOF names: {dups}")

        vel = np.ones(n_dof) if dof_velocities is None else np.asarray(dof_velocities, float)
        if vel.shape != (n_dof,) or not np.all(np.isfinite(vel)):
            problems.append(f"dof_velocities must be ({n_dof},) finite, got shape {vel.shape}")
            vel = np.ones(n_dof)
        brk = np.zeros(n_dof, bool) if breakaway is None else np.asarray(breakaway, dtype=bool)
        if brk.shape != (n_dof,):
            problems.append(f"breakaway must have shape ({n_dof},), got {brk.shape}")
            brk = np.zeros(n_dof, bool)

        T_root = np.eye(4) if T_hand_root is None else np.asarray(T_hand_root, float)
        if T_root.shape != (4, 4) or not np.all(np.isfinite(T_root)):
            problems.append(f"T_hand_root must be a finite (4, 4) transform, got {T_root.shape}")
            T_root = np.eye(4)

        # ---- links -------------------------------------------------------------
        if not links:
            problems.append("the hand has no links")
        link_names = [lk.name for lk in links]
        link_index = {}
        for i, ln in enumerate(link_names):
            if ln in link_index:
                problems.append(f"duplicate link name '{ln}'")
            else:
                link_index[ln] = i

        # ---- joints ------------------------------------------------------------
        joint_names = [j.name for j in joints]
        if len(set(joint_names)) != len(joint_names):
            dups = sorted({j for j in joint_names if joint_names.count(j) > 1})
            problems.append(f"duplicate joint names: {dups}")
        n_j = len(joints)
        types = np.zeros(n_j, np.int64)
        origins = np.tile(np.eye(4), (n_j, 1, 1))
        axes = np.zeros((n_j, 3))
        axes[:, 2] = 1.0
        parent_idx = np.full(n_j, -1, np.int64)
        child_idx = np.full(n_j, -1, np.int64)
        parent_joint_of = {}  # child link index -> joint index
        for k, j in enumerate(joints):
            where = f"joint '{j.name}'"
            if j.type not in _TYPE_CODE:
                problems.append(f"{where}: unknown type '{j.type}' (expected one of {JOINT_TYPES})")
            else:
                types[k] = _TYPE_CODE[j.type]
            for role in ("parent", "child"):
                ln = getattr(j, role)
                if ln not in link_index:
                    problems.append(f"{where}: {role} link '{ln}' does not exist")
            if j.parent in link_index:
                parent_idx[k] = link_index[j.parent]
            if j.child in link_index:
                ci = link_index[j.child]
                child_idx[k] = ci
                if ci in parent_joint_of:
                    other = joints[parent_joint_of[ci]].name
                    problems.append(
                        f"link '{j.child}' is the child of two joints ('{other}' and '{j.name}')"
                    )
                else:
                    parent_joint_of[ci] = k
            if j.parent == j.child:
                problems.append(f"{where}: parent and child are the same link '{j.child}'")
            if j.origin.shape != (4, 4) or not np.all(np.isfinite(j.origin)):
                problems.append(f"{where}: origin must be a finite (4, 4) transform")
            else:
                origins[k] = j.origin
            if j.type != "fixed":
                nrm = float(np.linalg.norm(j.axis)) if j.axis.shape == (3,) else 0.0
                if j.axis.shape != (3,) or not np.isfinite(nrm) or nrm < 1e-12:
                    problems.append(f"{where}: axis must be a non-zero finite (3,) vector")
                else:
                    axes[k] = j.axis / nrm
                if np.isnan(j.lower) or np.isnan(j.upper):
                    problems.append(f"{where}: limit is NaN")
                elif j.lower > j.upper:
                    problems.append(f"{where}: lower limit {j.lower:g} > upper limit {j.upper:g}")
                if not (-1 <= j.dof < n_dof):
                    problems.append(f"{where}: dof index {j.dof} out of range [-1, {n_dof})")
            elif j.dof >= n_dof or j.dof < -1:
                problems.append(f"{where}: dof index {j.dof} out of range [-1, {n_dof})")
            if not (np.isfinite(j.multiplier) and np.isfinite(j.offset)):
                problems.append(f"{where}: multiplier and offset must be finite")
        for lk in links:
            if lk.parent_joint is not None and lk.name in link_index:
                k = parent_joint_of.get(link_index[lk.name])
                actual = None if k is None else joints[k].name
                if actual != lk.parent_joint:
                    problems.append(
                        f"link '{lk.name}': parent_joint '{lk.parent_joint}' does not match "
                        f"the joints (parent joint {actual!r})"
                    )

        # ---- tree: one root, no cycle -------------------------------------------
        order: list[int] = []
        root = -1
        if links and len(link_index) == len(links):
            roots = [i for i in range(len(links)) if i not in parent_joint_of]
            if len(roots) > 1:
                problems.append(
                    "more than one root link (links without a parent joint): "
                    + ", ".join(f"'{link_names[i]}'" for i in roots)
                )
            elif not roots:
                problems.append("kinematic cycle: every link has a parent joint (no root link)")
            else:
                root = roots[0]
                children: dict[int, list[int]] = {}
                for k in range(n_j):
                    if parent_idx[k] >= 0 and child_idx[k] >= 0:
                        children.setdefault(int(parent_idx[k]), []).append(k)
                stack = [root]
                seen = {root}
                while stack:
                    li = stack.pop(0)
                    for k in children.get(li, []):
                        ci = int(child_idx[k])
                        if ci in seen:
                            continue
                        seen.add(ci)
                        order.append(k)
                        stack.append(ci)
                unreached = [link_names[i] for i in range(len(links)) if i not in seen]
                if unreached:
                    problems.append(
                        "kinematic cycle through links " + ", ".join(f"'{n}'" for n in unreached)
                    )
        if problems:
            raise HandModelError(f"invalid hand model '{self.name}'", problems=problems)

        # ---- store ---------------------------------------------------------------
        self._links = tuple(
            lk
            if lk.parent_joint is not None or i not in parent_joint_of
            else Link(lk.name, lk.mesh, joints[parent_joint_of[i]].name)
            for i, lk in enumerate(links)
        )
        self._joints = tuple(joints)
        self._link_names = tuple(link_names)
        self._link_index = link_index
        self._joint_names = tuple(joint_names)
        self._dof_names = tuple(dof_names)
        self._dof_limits = _readonly(limits)
        self._dof_velocities = _readonly(vel)
        brk = np.array(brk, dtype=bool)
        brk.setflags(write=False)
        self._breakaway = brk
        self._T_hand_root = _readonly(T_root)
        self._root = root
        self._order = np.asarray(order, np.int64)
        self._types = types
        self._origins = origins
        self._axes = axes
        self._parent_idx = parent_idx
        self._child_idx = child_idx
        self._jdof = np.array([j.dof if j.type != "fixed" else -1 for j in joints], np.int64)
        self._jmult = np.array([j.multiplier for j in joints], np.float64)
        self._joff = np.array([j.offset for j in joints], np.float64)
        self._jlower = np.array([j.lower if j.type != "fixed" else 0.0 for j in joints])
        self._jupper = np.array([j.upper if j.type != "fixed" else 0.0 for j in joints])
        self._driven = np.flatnonzero(self._jdof >= 0)
        K = np.zeros((n_j, 3, 3))
        x, y, z = axes[:, 0], axes[:, 1], axes[:, 2]
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -z, y, -x
        K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = z, -y, x
        self._RoK = origins[:, :3, :3] @ K
        self._RoK2 = origins[:, :3, :3] @ (K @ K)

        # links moved by each DOF
        mask = np.zeros((n_dof, len(links)), dtype=bool)
        for k in order:
            p, c = parent_idx[k], child_idx[k]
            mask[:, c] = mask[:, p]
            if self._jdof[k] >= 0 and self._jmult[k] != 0.0:
                mask[self._jdof[k], c] = True
        mask.setflags(write=False)
        self._dof_link_mask = mask

        # open configuration
        if open_configuration is None:
            q0 = np.where(vel > 0, limits[:, 0], np.where(vel < 0, limits[:, 1], 0.0))
            q0 = np.clip(q0, limits[:, 0], limits[:, 1])
            q0 = np.where(np.isfinite(q0), q0, 0.0)
        else:
            q0 = np.asarray(open_configuration, dtype=np.float64)
            if q0.shape != (n_dof,) or not np.all(np.isfinite(q0)):
                raise HandModelError(
                    f"invalid hand model '{self.name}'",
                    problems=[f"open_configuration must be ({n_dof},) finite, got {q0.shape}"],
                )
            bad = [
                dof_names[i]
                for i in range(n_dof)
                if q0[i] < limits[i, 0] - LIMIT_TOLERANCE or q0[i] > limits[i, 1] + LIMIT_TOLERANCE
            ]
            if bad:
                raise HandModelError(
                    f"invalid hand model '{self.name}'",
                    problems=[f"open_configuration outside the DOF limits for {bad}"],
                )
        self._q_open = _readonly(q0)

        # grids (computed once, in the link frame)
        self._grid_spec = None
        self._grids: tuple = ()
        if grids is not None:
            self._set_grids(grids)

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
        return new

    def with_grids(self, grids) -> HandModel:
        """A copy of this hand with grids built from ``grids`` (spec, path or list of dicts)."""
        new = copy.copy(self)
        new._set_grids(grids)
        return new

    # --------------------------------------------------------------- q handling
    def _check_q(self, q, strict: bool = False) -> np.ndarray:
        """``q`` ``(n_dof,)`` or ``(B, n_dof)`` -> validated, clipped ``(B, n_dof)`` float64."""
        try:
            arr = np.array(q, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(f"q for hand '{self.name}' is not numeric: {exc}") from None
        if arr.ndim == 1:
            arr = arr[None]
        n = self.n_dof
        if arr.ndim != 2 or arr.shape[1] != n:
            raise ConfigurationError(
                f"q for hand '{self.name}' must have shape ({n},) or (B, {n}) "
                f"(DOFs: {', '.join(self._dof_names)}), got {np.shape(q)}"
            )
        if not np.all(np.isfinite(arr)):
            bad_rows, bad_cols = np.nonzero(~np.isfinite(arr))
            names = sorted({self._dof_names[c] for c in bad_cols})
            raise ConfigurationError(
                f"q for hand '{self.name}' has {len(bad_rows)} non-finite (NaN/inf) values "
                f"in DOF(s) {names} (first at configuration {int(bad_rows[0])})"
            )
        lo, hi = self._dof_limits[:, 0], self._dof_limits[:, 1]
        below = arr < lo - LIMIT_TOLERANCE
        above = arr > hi + LIMIT_TOLERANCE
        out = below | above
        if out.any():
            cols = np.flatnonzero(out.any(axis=0))
            detail = "; ".join(
                f"'{self._dof_names[c]}' in [{lo[c]:.6g}, {hi[c]:.6g}]"
                f" got {arr[out[:, c], c][0]:.6g}"
                for c in cols[:6]
            )
            msg = (
                f"q for hand '{self.name}': {int(out.sum())} value(s) outside the DOF limits "
                f"({detail})"
            )
            if strict:
                raise ConfigurationError(msg)
            warnings.warn(msg + "; clipped", JointLimitWarning, stacklevel=3)
        return np.clip(arr, lo, hi)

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
        kernel = _fk_kernel_serial if jv.shape[0] < _SERIAL_BELOW else _fk_kernel
        kernel(
            np.ascontiguousarray(jv, dtype=np.float64),
            self._order,
            self._parent_idx,
            self._child_idx,
            self._types,
            self._origins,
            self._axes,
            self._RoK,
            self._RoK2,
            np.ascontiguousarray(self._T_hand_root),
            self._root,
            out,
        )
        return out

    def _fk_numpy(self, jv: np.ndarray) -> np.ndarray:
        # One vectorised pass over the batch per joint, in topological order. Per joint:
        # R_child = R_parent @ (R_o + sin(v) R_o K + (1 - cos(v)) R_o K^2)   (revolute)
        # with the constant products R_o K, R_o K^2 precomputed (Rodrigues folded into the
        # origin), so each joint costs one batched 3x3 product.
        B = jv.shape[0]
        nl = self.n_links
        Rs: list = [None] * nl
        ts: list = [None] * nl
        R0 = self._T_hand_root[:3, :3]
        t0 = self._T_hand_root[:3, 3]
        Rs[self._root] = np.broadcast_to(R0, (B, 3, 3))
        ts[self._root] = np.broadcast_to(t0, (B, 3))
        RoK, RoK2 = self._RoK, self._RoK2
        for k in self._order:
            p = self._parent_idx[k]
            c = self._child_idx[k]
            Rp, tp = Rs[p], ts[p]
            Ro = self._origins[k, :3, :3]
            to = self._origins[k, :3, 3]
            t_c = tp + Rp @ to
            typ = self._types[k]
            if typ == _REVOLUTE:
                v = jv[:, k]
                M = Ro + np.sin(v)[:, None, None] * RoK[k]
                M += (1.0 - np.cos(v))[:, None, None] * RoK2[k]
                R_c = np.matmul(Rp, M)
            else:
                R_c = Rp @ Ro
                if typ == _PRISMATIC:
                    t_c = t_c + (R_c @ self._axes[k]) * jv[:, k, None]
            Rs[c], ts[c] = R_c, t_c
        T = np.empty((B, nl, 4, 4))
        for i in range(nl):
            T[:, i, :3, :3] = Rs[i]
            T[:, i, :3, 3] = ts[i]
        T[:, :, 3, :3] = 0.0
        T[:, :, 3, 3] = 1.0
        return T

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


@njit(cache=True, inline="always")
def _fk_one(jv, order, parent, child, types, origins, axes, RoK, RoK2, T_root, root, out, M):
    """Forward kinematics of one configuration ``jv`` (n_joints,) into ``out``
    (n_links, 4, 4); ``M`` (3, 3) is scratch. Shared with the closing loop."""
    for i in range(4):
        for j in range(4):
            out[root, i, j] = T_root[i, j]
    for kk in range(order.shape[0]):
        k = order[kk]
        p = parent[k]
        c = child[k]
        v = jv[k]
        if types[k] == 0:
            s = np.sin(v)
            c1 = 1.0 - np.cos(v)
            for i in range(3):
                for j in range(3):
                    M[i, j] = origins[k, i, j] + s * RoK[k, i, j] + c1 * RoK2[k, i, j]
        else:
            for i in range(3):
                for j in range(3):
                    M[i, j] = origins[k, i, j]
        for i in range(3):
            acc_t = out[p, i, 3]
            for m in range(3):
                acc_t += out[p, i, m] * origins[k, m, 3]
            for j in range(3):
                acc = 0.0
                for m in range(3):
                    acc += out[p, i, m] * M[m, j]
                out[c, i, j] = acc
            out[c, i, 3] = acc_t
        if types[k] == 1:
            for i in range(3):
                d = 0.0
                for m in range(3):
                    d += out[c, i, m] * axes[k, m]
                out[c, i, 3] += d * v
        out[c, 3, 0] = 0.0
        out[c, 3, 1] = 0.0
        out[c, 3, 2] = 0.0
        out[c, 3, 3] = 1.0


def _fk_impl(jv, order, parent, child, types, origins, axes, RoK, RoK2, T_root, root, out):
    """Forward kinematics for a batch; parallel over configurations (see ``_fk_numpy``)."""
    for b in prange(jv.shape[0]):
        M = np.empty((3, 3))
        _fk_one(
            jv[b], order, parent, child, types, origins, axes, RoK, RoK2, T_root, root, out[b], M
        )


_fk_kernel = njit(cache=True, parallel=True, fastmath=False)(_fk_impl)
#: small batches skip the thread-pool start-up of the parallel kernel
_fk_kernel_serial = njit(cache=True, fastmath=False)(_fk_impl)
_SERIAL_BELOW = 256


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
