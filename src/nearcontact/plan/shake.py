"""The planner's one call into physics: the MuJoCo shake test of planned grasps.

:func:`shake` is the only function of :mod:`nearcontact.plan` that runs the
simulator (through the public :func:`nearcontact.shake_test`, ``pip install
'nearcontact[mujoco]'``); everything else here builds on it, so a change of the
physics API is adapted in one place. By default the shake test puts the object on a
table at its lowest vertex (grasps meant for it are planned with ``table=True``); a plan
made without a table is shaken on the free-floating object (``support="free"``,
:func:`shake_support`). :func:`physics_check` is the planner's "check in physics".
"""

from __future__ import annotations

import logging

import numpy as np

__all__ = ["diverse_head", "physics_check", "shake", "shake_grasps", "shake_support"]

log = logging.getLogger(__name__)


def shake(hand, mesh, T_object_hand, q0, *, seed: int = 0, **kwargs):
    """One shake trial of the pre-grasp ``(T_object_hand (4, 4), q0 (n_dof,))`` of
    ``hand`` on ``mesh`` (object frame); ``kwargs`` go to :func:`nearcontact.shake_test`
    (e.g. ``noise_xyz``, ``noise_rpy``). Returns its :class:`nearcontact.ShakeResult`."""
    import nearcontact as nc

    kwargs.setdefault("record_hz", 0.0)
    return nc.shake_test(hand, mesh, T_object_hand, q0, seed=int(seed), **kwargs)


def shake_grasps(hand, mesh, T_object_hand, q0, *, trials: int = 1, seed: int = 0, **kwargs):
    """Shake every grasp ``trials`` times (trial ``t`` of grasp ``i`` uses seed
    ``seed + 1000 i + t``; without pose noise the trials of a grasp are identical, MuJoCo
    being deterministic).

    Returns a dict: ``held`` (n, trials) bool, ``reasons`` (n, trials) str, ``rate``
    (fraction of all trials held), ``n_trials``.
    """
    T = np.asarray(T_object_hand, dtype=np.float64).reshape(-1, 4, 4)
    Q = np.asarray(q0, dtype=np.float64).reshape(len(T), -1)
    held = np.zeros((len(T), int(trials)), dtype=bool)
    reasons = np.empty((len(T), int(trials)), dtype=object)
    for i in range(len(T)):
        for t in range(int(trials)):
            r = shake(hand, mesh, T[i], Q[i], seed=seed + 1000 * i + t, **kwargs)
            held[i, t] = bool(r.success)
            reasons[i, t] = str(r.reason)
    log.info("shake: %d of %d trials held", held.sum(), held.size)
    return {
        "held": held,
        "reasons": reasons,
        "rate": float(held.mean()) if held.size else float("nan"),
        "n_trials": int(held.size),
    }


def shake_support(table_z) -> str:
    """The shake test's ``support`` for grasps planned with ``table_z`` (``None``: planned
    without a table -> ``"free"``, the object floating weightless until the lift; else
    ``"table"``, the shake test's table at the object's lowest vertex)."""
    return "free" if table_z is None else "table"


def diverse_head(approach, order, k: int, min_angle: float) -> tuple[np.ndarray, int]:
    """The ``k`` candidates of ``order`` a mode-diverse physics check shakes.

    Walks ``order`` (best first) and takes a candidate when its approach direction is at
    least ``min_angle`` from that of every candidate taken so far; when fewer than
    ``k`` are found, the best remaining ones of ``order`` fill the set. ``min_angle = 0``
    gives ``order[:k]``.

    Parameters
    ----------
    approach : (N, 3) float
        Approach directions (unit vectors, object frame) of all candidates, indexed by
        the entries of ``order`` (the hand's ``+z``: ``T_object_hand[:, :3, 2]``).
    order : (R,) int
        Ranked candidate indices, best first.
    k : int
        How many to choose (at most ``R``).
    min_angle : float, radians
        Smallest angle between the approach directions of two greedily taken candidates.

    Returns
    -------
    (chosen (min(k, R),) int -- candidate indices in the order they appear in ``order``,
    n_diverse int -- how many of them the greedy pass took before the filling)
    """
    order = np.asarray(order, dtype=np.int64)
    k = max(0, min(int(k), len(order)))
    if min_angle <= 0 or k == 0:
        return order[:k].copy(), k
    d = np.asarray(approach, dtype=np.float64)[order]
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    cos_max = np.cos(min(float(min_angle), np.pi))
    taken = np.zeros(len(order), dtype=bool)
    picked: list[int] = []
    for j in range(len(order)):
        if len(picked) == k:
            break
        if not picked or np.all(d[picked] @ d[j] <= cos_max + 1e-12):
            picked.append(j)
            taken[j] = True
    n_diverse = len(picked)
    rest = np.flatnonzero(~taken)[: k - n_diverse]
    taken[rest] = True
    return order[np.flatnonzero(taken)], n_diverse


def physics_check(hand, obj, T_object_hand, q0, order, k: int, *, trials: int = 1,
                  table_z=None, seed: int = 0, diverse: float = 0.0, **kwargs):  # fmt: skip
    """Shake ``k`` candidates of ``order`` -- the ``k`` first, or with ``diverse > 0``
    the :func:`diverse_head` -- and re-rank (the planner's "check in physics",
    :func:`~nearcontact.plan.search.plan_grasps` ``physics_check``).

    Each checked candidate is shaken ``trials`` times (:func:`shake_grasps`; with more
    than one trial, pose noise ``noise_xyz`` 2 mm / ``noise_rpy`` 0.05 rad unless
    ``kwargs`` set them), on the support its plan implies (:func:`shake_support`).
    The new order: checked candidates held in at least one trial, by held fraction then
    by their place in ``order``; then the unchecked rest of ``order``; then the checked
    candidates never held (a known failure ranks below an untested grasp).

    Parameters
    ----------
    T_object_hand : (N, 4, 4), q0 : (N, n_dof)
        Every candidate's pre-grasp (object frame, metres / DOF values).
    order : (R,) int
        Ranked candidate indices, best first.
    diverse : float, radians
        0: shake ``order[:k]``. > 0: shake ``k`` candidates whose approach directions
        (``T_object_hand[:, :3, 2]``) differ pairwise by at least this angle
        (:func:`diverse_head`; filled up in rank order when fewer are found).

    Returns
    -------
    (new order (R,) int, held fraction (N,) float -- NaN where not shaken, reason (N,)
    object -- the commonest outcome of the candidate's trials, ``""`` where not shaken,
    info dict for the plan's meta: ``physics_chosen`` the shaken indices in rank order,
    ``physics_diverse`` the angle, ``physics_n_diverse`` how many the greedy pass took)
    """
    import time

    order = np.asarray(order, dtype=np.int64)
    n = len(T_object_hand)
    frac = np.full(n, np.nan)
    reason = np.full(n, "", dtype=object)
    head, n_diverse = diverse_head(T_object_hand[:, :3, 2], order, k, float(diverse))
    in_head = np.isin(order, head)
    kwargs.setdefault("support", shake_support(table_z))
    if int(trials) > 1:
        kwargs.setdefault("noise_xyz", 0.002)
        kwargs.setdefault("noise_rpy", 0.05)
    t0 = time.perf_counter()
    mesh = getattr(obj, "mesh", obj)
    got = shake_grasps(hand, mesh, T_object_hand[head], q0[head], trials=trials, seed=seed,
                       **kwargs)  # fmt: skip
    frac[head] = got["held"].mean(axis=1) if len(head) else frac[head]
    for j, i in enumerate(head):
        r, c = np.unique(got["reasons"][j].astype(str), return_counts=True)
        reason[i] = str(r[np.argmax(c)])
    rank = np.arange(len(head))
    good = frac[head] > 0
    by_held = head[good][np.lexsort((rank[good], -frac[head][good]))]
    new = np.concatenate([by_held, order[~in_head], head[~good]]).astype(np.int64)
    info = {
        "physics_check": int(len(head)),
        "physics_trials": int(trials),
        "physics_support": kwargs["support"],
        "physics_settings": {k: v for k, v in kwargs.items() if k != "support"},
        "physics_held": int(good.sum()),
        "physics_diverse": float(diverse),
        "physics_chosen": [int(i) for i in head],
        "physics_n_diverse": int(n_diverse),
        "physics_seconds": time.perf_counter() - t0,
    }
    log.info("physics check: %d of %d checked candidates held", good.sum(), len(head))
    return new, frac, reason, info
