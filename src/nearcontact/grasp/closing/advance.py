"""The advancement loop of :func:`~nearcontact.grasp.closing.close_hand`.

One grasp per thread (:func:`close_kernel`); each iteration:

1. joint values of the current DOF values (frozen joints hold their value), the joints
   that move and the links they move (:func:`_joint_state`);
2. link poses (:func:`nearcontact.hands._fk.fk_one`) and, when a joint stopped or froze,
   the clusters' speed bounds (:func:`_update_speeds`);
3. every moving link's distance and safe step (:func:`_evaluate_links`,
   :func:`~.bounds.link_step`), lowered by its pairs with other links of the hand
   (:func:`~.selfcollision.self_step`) when self-collision is on;
4. contacts: per DOF, links within the threshold stop it or break it away
   (:func:`_contact_logic`);
5. each DOF group advances by its common step, clamped to the DOF limits
   (:func:`_advance`).

State lives in the bundles :class:`ClosingState` (per grasp, updated in place) and
:class:`Drive` (per call); :class:`LoopWork` holds one thread's scratch arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from ...hands._fk import fk_one
from .bounds import StepWork, link_step, pose_3x4
from .constants import LIMIT_REACHED, SKIP_FACTOR, STOP_CONTACT, STOP_LIMIT, STOP_SELF_CONTACT
from .selfcollision import new_self_work, self_step


class ClosingState(NamedTuple):
    """Per-grasp state of the closing (B grasps), updated in place by the kernel."""

    T_oh: np.ndarray  #: (B, 4, 4) hand poses in the object frame
    q: np.ndarray  #: (B, D) DOF values
    q_start: np.ndarray  #: (B, D) pre-shapes
    active: np.ndarray  #: (B, D) bool: the DOF still moves
    reason: np.ndarray  #: (B, D) int8 stop reason (constants.STOP_*)
    frozen: np.ndarray  #: (B, J) bool: the joint froze by breakaway
    fval: np.ndarray  #: (B, J) value of a frozen joint
    frozen_q: np.ndarray  #: (B, J) DOF value at which the joint froze (NaN if not)
    t_first: np.ndarray  #: (B,) closing time of the first contact (inf if none)
    n_iter: np.ndarray  #: (B,) int64 iterations run


class Drive(NamedTuple):
    """What drives the DOFs, per call."""

    vel: np.ndarray  #: (D,) closing velocities
    target: np.ndarray  #: (D,) the limit each DOF closes to
    absmv: np.ndarray  #: (J,) |multiplier| |velocity of its DOF|
    U: np.ndarray  #: (J, L) bool: joint j moves link l (HandModel.ancestor_mask)
    speed: np.ndarray  #: (K, J) cluster speed bounds per unit joint speed
    link_group: np.ndarray  #: (L,) int64 DOF group moving each link (-1: none)
    dof_group: np.ndarray  #: (D,) int64 group of each DOF (-1: static)
    n_groups: int
    breakaway: np.ndarray  #: (D,) bool
    max_steps: int
    thr: float  #: contact threshold (m)
    self_collision: bool  #: check the hand's link pairs (:mod:`.selfcollision`)


class LoopWork(NamedTuple):
    """One thread's scratch arrays of :func:`close_kernel`."""

    jv: np.ndarray  #: (J,) joint values
    mov: np.ndarray  #: (J,) bool: the joint moves
    drv: np.ndarray  #: (J,) bool: the joint is driven by the DOF at hand (contact logic)
    w: np.ndarray  #: (J,) joint speeds
    w_prev: np.ndarray  #: (J,) joint speeds of the last speed-bound update
    frz0: np.ndarray  #: (J,) bool: frozen joints at the start of the contact logic
    T_hl: np.ndarray  #: (L, 4, 4) link poses (hand frame)
    M: np.ndarray  #: (3, 3) FK scratch
    T: np.ndarray  #: (3, 4) link pose (object frame)
    vl: np.ndarray  #: (L,) largest cluster speed bound per link
    t_prev: np.ndarray  #: (n_groups,) last step of each group
    dl: np.ndarray  #: (L,) link distances
    taul: np.ndarray  #: (L,) safe steps per link
    on: np.ndarray  #: (L,) bool: the link has geometry and moves
    hit: np.ndarray  #: (L,) bool
    brk: np.ndarray  #: (L,) bool
    act: np.ndarray  #: (D,) bool: active DOFs
    tg: np.ndarray  #: (n_groups,) step of each group
    ds: np.ndarray  #: (L,) self distances (inf without self-collision)


@njit(cache=True)
def _new_work(J, L, D, K, P, n_groups):
    loop = LoopWork(
        np.empty(J), np.zeros(J, np.bool_), np.zeros(J, np.bool_), np.zeros(J),
        np.full(J, -1.0), np.zeros(J, np.bool_), np.empty((L, 4, 4)), np.empty((3, 3)),
        np.empty((3, 4)), np.zeros(L), np.full(max(n_groups, 1), np.inf), np.empty(L),
        np.empty(L), np.zeros(L, np.bool_), np.zeros(L, np.bool_), np.zeros(L, np.bool_),
        np.zeros(D, np.bool_), np.empty(max(n_groups, 1)), np.full(L, np.inf),
    )  # fmt: skip
    step = StepWork(
        np.zeros(K),
        np.zeros(max(K, 1)),
        np.empty(P),
        np.zeros(max(K, 1), np.int8),
        np.full(max(K, 1), np.inf),  # nothing evaluated yet
    )
    return loop, step


# Every function reads the bundle fields it loops over once, into locals: in hot loops
# each read of an array field of a bundle can cost a reference-count update that numba
# does not prune.
@njit(cache=True, inline="always")
def _links_on(drive, hs, lw):
    """``lw.on``: links with geometry that a moving joint moves."""
    U = drive.U
    mov = lw.mov
    on = lw.on
    has_mesh = hs.has_mesh
    J = mov.shape[0]
    for li in range(on.shape[0]):
        o = False
        if has_mesh[li]:
            for j in range(J):
                if mov[j] and U[j, li]:
                    o = True
                    break
        on[li] = o


@njit(cache=True, inline="always")
def _moving_joints(b, state, kin, lw):
    """``lw.mov``: joints driven by an active DOF and not frozen."""
    dof = kin.dof
    mov = lw.mov
    act = lw.act
    frozen = state.frozen
    for j in range(mov.shape[0]):
        d = dof[j]
        mov[j] = d >= 0 and act[max(d, 0)] and not frozen[b, j]


@njit(cache=True)
def _joint_state(b, state, drive, kin, hs, lw):
    """Joint values (coupling, joint limits, frozen joints), moving joints and links."""
    dof = kin.dof
    mult = kin.multiplier
    off = kin.offset
    lower = kin.lower
    upper = kin.upper
    q = state.q
    frozen = state.frozen
    fval = state.fval
    jv = lw.jv
    for j in range(jv.shape[0]):
        if dof[j] >= 0:
            x = q[b, dof[j]] * mult[j] + off[j]
        else:
            x = 0.0 + off[j]
        x = min(max(x, lower[j]), upper[j])
        jv[j] = fval[b, j] if frozen[b, j] else x
    _moving_joints(b, state, kin, lw)
    mov = lw.mov
    w = lw.w
    absmv = drive.absmv
    for j in range(jv.shape[0]):
        w[j] = absmv[j] if mov[j] else 0.0
    _links_on(drive, hs, lw)


@njit(cache=True)
def _update_speeds(drive, hs, lw, sw):
    """Cluster speed bounds ``sw.speed`` and per-link maxima ``lw.vl``; they change only
    when a joint stops or freezes."""
    w, w_prev, per_joint, speed, vl, link_cl = (
        lw.w,
        lw.w_prev,
        drive.speed,
        sw.speed,
        lw.vl,
        hs.link_cl,
    )
    J = w.shape[0]
    changed = False
    for j in range(J):
        if w[j] != w_prev[j]:
            changed = True
        w_prev[j] = w[j]
    if not changed:
        return
    for li in range(vl.shape[0]):
        vmax = 0.0
        for k in range(link_cl[li], link_cl[li + 1]):
            acc = 0.0
            for j in range(J):
                acc += w[j] * per_joint[k, j]
            speed[k] = acc
            if acc > vmax:
                vmax = acc
        vl[li] = vmax


@njit(cache=True)
def _evaluate_links(b, state, drive, hs, ob, og, lg, lw, sw):
    """Distance ``lw.dl`` and safe step ``lw.taul`` of every moving link; True when one
    is within the threshold.

    Hand self-collision (:func:`~.selfcollision.self_step`, called after this) lowers
    ``lw.taul`` and sets ``lw.ds``, the distance of each moving link to the others.
    """
    on = lw.on
    dl = lw.dl
    taul = lw.taul
    T_oh = state.T_oh
    T_hl = lw.T_hl
    T = lw.T
    link_group = drive.link_group
    t_prev = lw.t_prev
    vl = lw.vl
    thr = drive.thr
    half = 0.5 * thr
    any_contact = False
    for li in range(on.shape[0]):
        dl[li] = np.inf
        taul[li] = np.inf
        if not on[li]:
            continue
        pose_3x4(T_oh, b, T_hl, li, T)
        t_skip = -1.0
        if link_group[li] >= 0:
            t_skip = SKIP_FACTOR * t_prev[link_group[li]]
        d, tau = link_step(T, li, vl[li], t_skip, half, hs, ob, og, lg, sw)
        dl[li] = d
        taul[li] = tau
        if d <= thr:
            any_contact = True
    return any_contact


@njit(cache=True, inline="always")
def _touching_links(dd, drive, kin, lw):
    """``lw.drv``: joints of DOF ``dd`` not frozen; ``lw.hit``: links they move within
    the threshold of the object or of another link. True if there is one."""
    dof = kin.dof
    drv = lw.drv
    frz0 = lw.frz0
    hit = lw.hit
    on = lw.on
    dl = lw.dl
    ds = lw.ds
    U = drive.U
    thr = drive.thr
    J = drv.shape[0]
    for j in range(J):
        drv[j] = dof[j] == dd and not frz0[j]
    any_hit = False
    for li in range(hit.shape[0]):
        h = False
        if on[li] and (dl[li] <= thr or ds[li] <= thr):
            for j in range(J):
                if drv[j] and U[j, li]:
                    h = True
                    break
        hit[li] = h
        if h:
            any_hit = True
    return any_hit


@njit(cache=True)
def _dof_contact(b, dd, state, drive, kin, lw):
    """DOF ``dd`` has touching links: it stops (some touching link is moved by its last
    driven joints, or it has no breakaway), or it breaks away (its joints that move a
    touching link freeze, the others keep closing). A touch of another link only
    (self-collision) is not the first contact and stops with ``STOP_SELF_CONTACT``."""
    drv = lw.drv
    hit = lw.hit
    brk = lw.brk
    dl = lw.dl
    thr = drive.thr
    U = drive.U
    jv = lw.jv
    q = state.q
    J = drv.shape[0]
    stop = False
    on_object = False  # a touching link touches the object
    stop_object = False  # a stopping link touches the object
    breakaway = drive.breakaway[dd]
    for li in range(hit.shape[0]):
        others = False
        if breakaway and hit[li]:
            for j in range(J):
                if drv[j] and not U[j, li]:
                    others = True
                    break
        brk[li] = hit[li] and others
        if hit[li] and dl[li] <= thr:
            on_object = True
        if hit[li] and not others:
            stop = True
            stop_object = stop_object or dl[li] <= thr
    if on_object:
        t_ev = abs(q[b, dd] - state.q_start[b, dd]) / abs(drive.vel[dd])
        if t_ev < state.t_first[b]:
            state.t_first[b] = t_ev
    if stop:
        state.active[b, dd] = False
        state.reason[b, dd] = STOP_CONTACT if stop_object else STOP_SELF_CONTACT
        return
    frozen = state.frozen
    fval = state.fval
    frozen_q = state.frozen_q
    for j in range(J):
        if not drv[j]:
            continue
        for li in range(brk.shape[0]):
            if brk[li] and U[j, li]:
                frozen[b, j] = True
                fval[b, j] = jv[j]
                frozen_q[b, j] = q[b, dd]
                break


@njit(cache=True)
def _contact_logic(b, state, drive, kin, hs, lw):
    """Stop / breakaway of every active DOF with a touching link (on the state at the
    start of the step), then the moving joints and links again."""
    frz0 = lw.frz0
    frozen = state.frozen
    act = lw.act
    active = state.active
    for j in range(frz0.shape[0]):
        frz0[j] = frozen[b, j]
    for dd in range(act.shape[0]):
        if act[dd] and _touching_links(dd, drive, kin, lw):
            _dof_contact(b, dd, state, drive, kin, lw)
    for dd in range(act.shape[0]):
        act[dd] = active[b, dd]
    _moving_joints(b, state, kin, lw)
    _links_on(drive, hs, lw)


@njit(cache=True)
def _advance(b, state, drive, hs, lw, sw):
    """Each DOF group advances by the smallest safe step of the links it moves (clamped
    to the DOF limits); every moving cluster's motion bound grows by its speed times it.

    Seam for compliant closing (parallel jaws): after a pad touches, a pose step here
    would translate ``state.T_oh[b]`` to follow it while the other finger keeps
    closing; the translation must then be added to ``sw.moved`` of every cluster.
    """
    tg = lw.tg
    on = lw.on
    taul = lw.taul
    t_prev = lw.t_prev
    act = lw.act
    link_group = drive.link_group
    dof_group = drive.dof_group
    link_cl = hs.link_cl
    moved = sw.moved
    speed = sw.speed
    q = state.q
    active = state.active
    reason = state.reason
    vel = drive.vel
    target = drive.target
    for g in range(tg.shape[0]):
        tg[g] = np.inf
    for li in range(on.shape[0]):
        g = link_group[li]
        if g >= 0 and on[li] and taul[li] < tg[g]:
            tg[g] = taul[li]
    # motion bound of every cluster over this step (links that no longer move are
    # never evaluated again)
    for li in range(on.shape[0]):
        g = link_group[li]
        if g >= 0 and on[li]:
            t = max(tg[g], 0.0)
            for k in range(link_cl[li], link_cl[li + 1]):
                moved[k] += speed[k] * t
    for g in range(drive.n_groups):
        t_prev[g] = max(tg[g], 0.0)
    for dd in range(act.shape[0]):
        g = dof_group[dd]
        if g < 0 or not act[dd]:
            continue
        t = max(tg[g], 0.0)
        new = q[b, dd] + vel[dd] * t
        sgn = 1.0 if vel[dd] > 0 else -1.0
        if (new - target[dd]) * sgn >= -LIMIT_REACHED:
            q[b, dd] = target[dd]
            active[b, dd] = False
            reason[b, dd] = STOP_LIMIT
        else:
            q[b, dd] = new


@njit(cache=True)
def _any_active(b, state, lw):
    act = lw.act
    active = state.active
    any_act = False
    for dd in range(act.shape[0]):
        act[dd] = active[b, dd]
        if act[dd]:
            any_act = True
    return any_act


@njit(cache=True)
def _close_one(b, state, drive, kin, hs, ob, og, lg, sc):
    """Close grasp ``b`` (module docstring); returns the iterations run."""
    J = kin.dof.shape[0]
    L = hs.has_mesh.shape[0]
    lw, sw = _new_work(
        J, L, drive.vel.shape[0], hs.cl_radius.shape[0], hs.pts.shape[0], drive.n_groups
    )
    scw = new_self_work(
        hs.cl_radius.shape[0], hs.gr_radius.shape[0], drive.n_groups, sc.pairs.shape[0]
    )
    it = 0
    while it < drive.max_steps:
        if not _any_active(b, state, lw):
            break
        it += 1
        _joint_state(b, state, drive, kin, hs, lw)
        fk_one(lw.jv, kin, lw.T_hl, lw.M)
        _update_speeds(drive, hs, lw, sw)
        contact = _evaluate_links(b, state, drive, hs, ob, og, lg, lw, sw)
        if drive.self_collision and self_step(b, sc, hs, lg, lw, drive, scw):
            contact = True
        if contact:
            _contact_logic(b, state, drive, kin, hs, lw)
        _advance(b, state, drive, hs, lw, sw)
    return it


@njit(cache=True, parallel=True)
def close_kernel(state, drive, kin, hs, ob, og, lg, sc):
    """The advancement loop (module docstring), one grasp per thread, state in place.

    ``kin`` is the hand's :class:`~nearcontact.hands.model.KinematicArrays`, ``hs`` its
    :class:`~.samples.HandSamples`, ``ob`` / ``og`` the object's
    :class:`~.bounds.ObjectArrays` / grid, ``lg`` the links' grids and ``sc`` the
    self-collision pairs (:class:`~.selfcollision.SelfCollision`, used when
    ``drive.self_collision``).
    """
    n_iter = state.n_iter  # unpacked: see the package docstring, "numba and bundles"
    for b in prange(n_iter.shape[0]):
        n_iter[b] = _close_one(b, state, drive, kin, hs, ob, og, lg, sc)
