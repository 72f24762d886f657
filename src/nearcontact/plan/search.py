"""``plan_grasps``: search pre-grasp pose and pre-shape for the best-scoring grasps.

Search: the cross-entropy method (CEM)
    Generation 0 draws ``population`` candidates uniformly over the search space
    (:mod:`nearcontact.plan.space`). Each later generation fits its sampling
    distribution to the *elite set* -- the ``elite_fraction x population`` best valid
    candidates found so far -- as a Gaussian mixture with one component per elite and a
    shared spread that shrinks geometrically (``scale = 0.25 x 0.6^(g-1)`` of each
    dimension's range; rotations ``0.6 x scale`` rad), the mixture form of CEM that
    Dex-Net 2.0 uses for grasp sampling, and draws ``population`` new candidates from
    it, 10 % of them (at least one) fresh uniform draws so a missed region can still be
    found. The generations share ``budget`` evenly (``n_generations``, default 5).

Restarts
    With ``restarts = R > 1`` the search is ``R`` independent CEM runs, each with its
    own child Generator drawn from the plan's ``rng`` and an equal share of ``budget``
    (the first ``budget mod R`` runs one candidate more), pooled before the ranking; the
    extras array ``restart`` says which run found a candidate. Why: at a few hundred
    candidates one run's optimum depends on the seed -- on cube-m seed 0 converged on
    tilted fingertip grasps (expected eps 0.043, none held), seed 1 on centred power
    grasps (0.12-0.16, 10 of 10 held) -- and the pool keeps whichever mode a run finds
    for the ranking to choose. ``restarts = 1`` is the single run on ``rng`` itself.

    Why CEM rather than simulated annealing (GraspIt!'s planner): a CEM generation is a
    *batch* -- its whole population is placed, closed (one batched
    :func:`~nearcontact.close_hand` call) and scored (one batched CNN forward pass or
    one batched closing of all noise variations) together, which is where this
    library's closing and features are fast; annealing is a chain of single proposals,
    each waiting for the previous score. The mixture keeps several modes (a side and a
    top grasp) alive where a single-Gaussian CEM would average them.

Validity (every candidate gets a score and a ``reason``)
    ``"ok"`` -- scored by the metric. Otherwise the score is the metric's failure value
    0.0 ("no force closure", the epsilon metrics' ``failure_value``) and the reason is
    one of ``"missed"`` (the approach line misses the object), ``"blocked"`` (the open
    hand could not be freed along its approach line), ``"table"`` (the open hand is
    closer than ``table_clearance`` to the table), ``"initial_collision"`` (the closing
    found a link inside the object at the start), ``"no_contact"`` (the hand closes on
    air: fewer than ``min_contact_links`` links touch) or ``"table_sweep"`` (a link
    passes below the table while closing, sampled at 4 configurations as
    :func:`~nearcontact.nominal_grasps` does). Invalid candidates never become elites
    and are ranked after every valid one.

Result
    A :class:`~nearcontact.plan.result.PlanResult`: every candidate evaluated, and the
    ranking -- valid candidates, best first, near-duplicates of a better one (within
    ``distinct_distance`` metres and ``distinct_angle`` radians) dropped. With
    ``rescore = k`` the first ``k`` ranked candidates are re-scored with the paper's
    full noise model (1,430 variations for the Barrett) and re-ordered by that value:
    the ranking is then those ``k`` by the full expected epsilon, followed by the rest by
    the search score. With ``physics_check = K`` the first ``K`` ranked candidates are
    then shaken in MuJoCo (:func:`~nearcontact.plan.shake.physics_check`): held ones
    first, the untested rest, then the shaken failures; ``score`` stays the metric's,
    the extras ``physics_held`` (fraction of trials held, NaN where not shaken) and
    ``physics_reason`` give the outcome. ``physics_diverse > 0`` (radians) shakes ``K``
    candidates of different approach directions instead of the ``K`` first
    (:func:`~nearcontact.plan.shake.diverse_head`).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, fields, replace

import numpy as np

from ..errors import ConfigurationError
from .metrics import Closed, closed_epsilon, make_metric, search_noise
from .space import Candidates, SearchSpace, approach_roll, rotation_angle

__all__ = ["plan_grasps", "PlanOptions", "evaluate_candidates", "REASONS"]

log = logging.getLogger(__name__)

#: Candidate status reasons (module docstring, "Validity").
REASONS = ("ok", "missed", "blocked", "table", "initial_collision", "no_contact", "table_sweep")


def evaluate_candidates(
    hand,
    obj,
    space: SearchSpace,
    cand: Candidates,
    metric,
    *,
    table_z: float | None = None,
    table_clearance: float = 0.005,
    min_contact_links: int = 1,
    clearance: float = 0.001,
) -> dict:
    """Place, close and score a batch of candidates (module docstring, "Validity").

    Returns a dict of per-candidate arrays: ``T_object_hand (B, 4, 4)`` (the pre-grasp
    pose), ``q0 (B, n_dof)``, ``q (B, n_dof)`` closed (NaN where not closed),
    ``near_contact_q (B, n_dof)``, ``joint_values (B, n_joints)`` closed (breakaway
    included), ``reason (B,)`` object, ``score (B,)``, ``eps`` and ``eps_reason`` (NaN / ``""`` where the metric did not compute them) and the
    metric's extras (NaN where absent). ``clearance`` (metres): every link of the open
    hand is placed at least this far from the object (:func:`~nearcontact.grasp.sampling.
    place_grasps`, default 1 mm).
    """
    from ..grasp.paper_grasps import table_gap
    from ..grasp.sampling import closing_check, hand_reach, place_grasps

    B = len(cand)
    q0 = space.preshape.q0(cand.z)
    reach = hand_reach(hand, q0)
    placed = place_grasps(
        hand, obj, space.start_poses(obj, cand, reach), q0, reach=reach, table_z=table_z,
        table_clearance=table_clearance, clearance=clearance,
    )  # fmt: skip
    T = placed.T_object_hand
    reason = placed.reason.copy()
    ok = placed.ok.copy()
    T[ok, :3, 3] -= cand.R[ok, :, 2] * cand.standoff[ok, None]
    if table_z is not None and ok.any():
        i = np.flatnonzero(ok)
        low = table_gap(hand, T[i], q0[i], table_z) < table_clearance
        reason[i[low]] = "table"
        ok[i[low]] = False
    n = hand.n_dof
    out = {
        "T_object_hand": T,
        "q0": q0,
        "q": np.full((B, n), np.nan),
        "near_contact_q": np.full((B, n), np.nan),
        "joint_values": np.full((B, hand.n_joints), np.nan),
        "score": np.zeros(B),
        "eps": np.full(B, np.nan),
        "eps_reason": np.full(B, "", dtype=object),
    }
    idx = np.flatnonzero(ok)
    if len(idx):
        bad, res = closing_check(hand, obj, T[idx], q0[idx], max(int(min_contact_links), 1),
                                 table_z)  # fmt: skip
        out["q"][idx] = res.q
        out["near_contact_q"][idx] = res.near_contact_q
        out["joint_values"][idx] = res.joint_values
        bad[np.asarray(res.initial_collision, bool)] = "initial_collision"
        reason[idx] = bad
        good = bad == "ok"
        gi = idx[good]
        if len(gi):
            closed = Closed(
                np.asarray(res.q)[good],
                np.asarray(res.near_contact_q)[good],
                [c for c, g in zip(res.contacts, good, strict=True) if g],
            )
            sc = metric.score(hand, obj, T[gi], q0[gi], closed)
            out["score"][gi] = sc.value
            for k, v in sc.extra.items():
                v = np.asarray(v)
                if k not in out:
                    text = v.dtype == object
                    out[k] = np.full(B, "" if text else np.nan, dtype=object if text else float)
                out[k][gi] = v
        out["_contacts"] = {int(i): c for i, c in zip(idx, res.contacts, strict=True)}
    out["reason"] = reason
    return out


def _elites(scores, valid, k):
    idx = np.flatnonzero(valid)
    if not len(idx):
        return idx
    order = idx[np.argsort(-scores[idx], kind="stable")]
    return order[: max(1, int(k))]


def _distinct(order, T, dist, angle):
    """Greedy non-maximum suppression over ``order`` (best first)."""
    keep = []
    for i in order:
        near = False
        for j in keep:
            if np.linalg.norm(T[i, :3, 3] - T[j, :3, 3]) < dist and (
                rotation_angle(T[i, :3, :3], T[j, :3, :3]) < angle
            ):
                near = True
                break
        if not near:
            keep.append(int(i))
    return np.asarray(keep, dtype=np.int64)


def _check_options(o) -> None:
    for name in ("physics_check", "physics_trials", "restarts"):
        v = getattr(o, name)
        lo = 0 if name == "physics_check" else 1
        if isinstance(v, bool) or not (isinstance(v, (int, np.integer)) and v >= lo):
            raise ConfigurationError(f"{name} must be an integer >= {lo}, got {v!r}")
    if o.physics_options is not None and not isinstance(o.physics_options, dict):
        raise ConfigurationError(f"physics_options must be a dict, got {o.physics_options!r}")
    d = o.physics_diverse
    number = isinstance(d, (int, float, np.number)) and not isinstance(d, bool)
    if not (number and np.isfinite(d) and d >= 0):
        raise ConfigurationError(f"physics_diverse must be a finite angle >= 0 rad, got {d!r}")
    c = o.clearance
    if isinstance(c, bool) or not (
        isinstance(c, (int, float, np.number)) and np.isfinite(c) and c > 0
    ):
        raise ConfigurationError(f"clearance must be a finite distance > 0 m, got {c!r}")


#: The smallest population per generation a restart's share of the budget may give.
MIN_POPULATION = 2


def _restart_budgets(budget: int, restarts: int, n_generations: int) -> list[int]:
    """Each restart's share of ``budget`` (the first ``budget mod restarts`` one more);
    a share under ``MIN_POPULATION`` candidates per generation is a ConfigurationError."""
    share = [budget // restarts + (1 if r < budget % restarts else 0) for r in range(restarts)]
    if restarts > 1 and share[-1] < MIN_POPULATION * n_generations:
        raise ConfigurationError(
            f"restarts={restarts} leave {share[-1]} of budget {budget} per restart, fewer "
            f"than {MIN_POPULATION} per generation over {n_generations} generations; raise "
            f"budget to >= {restarts * MIN_POPULATION * n_generations} or lower restarts / "
            "n_generations"
        )
    return share


def _check_args(budget, n_generations, elite_fraction, rescore):
    if not (isinstance(budget, (int, np.integer)) and budget >= 1):
        raise ConfigurationError(f"budget must be an integer >= 1, got {budget!r}")
    if not (isinstance(n_generations, (int, np.integer)) and n_generations >= 1):
        raise ConfigurationError(f"n_generations must be an integer >= 1, got {n_generations!r}")
    if not (0 < float(elite_fraction) <= 1):
        raise ConfigurationError(f"elite_fraction must be in (0, 1], got {elite_fraction!r}")
    if not (isinstance(rescore, (int, np.integer)) and rescore >= 0):
        raise ConfigurationError(f"rescore must be an integer >= 0, got {rescore!r}")


def _merge(parts: list[dict]) -> dict:
    keys = set().union(*(p.keys() for p in parts)) - {"_contacts"}
    out = {}
    for k in sorted(keys):
        arrs = []
        for p in parts:
            if k in p:
                arrs.append(p[k])
            else:  # an extra that a batch without valid candidates lacks
                ref = next(q[k] for q in parts if k in q)
                B = len(p["reason"])
                fill = "" if ref.dtype == object else np.nan
                arrs.append(np.full((B,) + ref.shape[1:], fill, dtype=ref.dtype))
        out[k] = np.concatenate(arrs)
    contacts, off = {}, 0
    for p in parts:
        for i, c in p.get("_contacts", {}).items():
            contacts[off + i] = c
        off += len(p["reason"])
    out["_contacts"] = contacts
    return out


def _cem(hand, obj, space, m, budget, n_generations, elite_fraction, rng, eval_kw):
    """Run the CEM generations (module docstring); returns (evaluations merged,
    candidates, generation index per candidate, schedule dict)."""
    pop = int(math.ceil(budget / n_generations))
    n_elite = max(2, int(round(elite_fraction * pop)))
    parts, gens, cands = [], [], []
    done, g = 0, 0
    while done < budget:
        n = min(pop, budget - done)
        el = np.zeros(0, dtype=np.int64)
        if g > 0:
            allp = _merge(parts)
            el = _elites(allp["score"], allp["reason"] == "ok", n_elite)
        n_fresh = max(1, int(round(0.1 * n))) if len(el) else n
        c = space.sample(n_fresh, rng)
        if n > n_fresh:
            parents = Candidates.concat(cands).take(rng.choice(el, size=n - n_fresh))
            c = Candidates.concat([space.perturb(parents, 0.25 * 0.6 ** (g - 1), rng), c])
        ev = evaluate_candidates(hand, obj, space, c, m, **eval_kw)
        parts.append(ev)
        cands.append(c)
        gens.append(np.full(n, g))
        ok = ev["reason"] == "ok"
        log.info(
            "generation %d: %d candidates, %d valid, best %.4g",
            g, n, ok.sum(), ev["score"][ok].max() if ok.any() else float("nan"),
        )  # fmt: skip
        done += n
        g += 1
    sched = {"n_generations": g, "population": pop, "n_elite": n_elite}
    return _merge(parts), Candidates.concat(cands), np.concatenate(gens), sched


def _restarts(hand, obj, space, m, budgets, o, rng, eval_kw):
    """``len(budgets)`` independent :func:`_cem` runs pooled (module docstring,
    "Restarts"); returns (evaluations merged, candidates, generation (N,), restart (N,),
    schedule dict). One restart runs on ``rng`` itself (bit-identical to no restarts)."""
    if len(budgets) == 1:
        rngs = [rng]
    else:  # child streams: one draw of 63-bit entropy each from the plan's rng
        rngs = [np.random.default_rng(int(s)) for s in rng.integers(0, 2**63, len(budgets))]
    evs, cands, gens, rst, scheds = [], [], [], [], []
    for r, (b, child) in enumerate(zip(budgets, rngs, strict=True)):
        ev, c, g, sched = _cem(hand, obj, space, m, b, o.n_generations, o.elite_fraction,
                               child, eval_kw)  # fmt: skip
        if len(budgets) > 1:
            ok = ev["reason"] == "ok"
            log.info("restart %d: %d candidates, best %.4g", r, b,
                     ev["score"][ok].max() if ok.any() else float("nan"))  # fmt: skip
        evs.append(ev)
        cands.append(c)
        gens.append(g)
        rst.append(np.full(len(g), r, dtype=np.int64))
        scheds.append(sched)
    sched = dict(scheds[0])  # the first restart has the largest share
    sched |= {"restarts": len(budgets), "restart_budgets": [int(b) for b in budgets]}
    ev = evs[0] if len(evs) == 1 else _merge(evs)
    return ev, Candidates.concat(cands), np.concatenate(gens), np.concatenate(rst), sched


def _rank(hand, obj, m, ev, rescore, noise, mu, distinct_distance, distinct_angle):
    """Ranking (valid, best first, distinct), re-scoring of the top ``rescore`` with the
    full noise model, and the closed epsilon of every ranked candidate (filled into
    ``ev``). Returns (order, search_score, expected_eps, full metric or None)."""
    from .metrics import ExpectedEpsMetric

    order = np.flatnonzero(ev["reason"] == "ok")
    order = order[np.argsort(-ev["score"][order], kind="stable")]
    if distinct_distance > 0 and distinct_angle > 0:
        order = _distinct(order, ev["T_object_hand"], distinct_distance, distinct_angle)
    search_score = ev["score"].copy()
    expected = np.full(len(search_score), np.nan)
    full = None
    if rescore and len(order):
        full = ExpectedEpsMetric(
            search_noise(hand, None, noise),
            mu=mu,
            collision_fails=getattr(m, "collision_fails", False),
        )
        top = order[:rescore]
        expected[top] = full.score(hand, obj, ev["T_object_hand"][top], ev["q0"][top]).value
        if m.name == "expected-eps":
            ev["score"][top] = expected[top]
            head = top[np.argsort(-expected[top], kind="stable")]
            order = np.concatenate([head, order[rescore:]])
    need = order[np.isnan(ev["eps"][order])]
    if len(need):  # the closed grasp's own epsilon (cheap; the CNN metric skips it)
        cs = [ev["_contacts"][int(i)] for i in need]
        ev["eps"][need], ev["eps_reason"][need] = closed_epsilon(obj, cs, mu=mu)
    return order, search_score, expected, full


@dataclass(frozen=True)
class PlanOptions:
    """Settings of :func:`plan_grasps` beyond hand, object, metric, budget and rng.

    Attributes
    ----------
    table_z : float, metres, optional
        Height of the support plane (object frame); implied by ``table=True``.
    table_clearance : float, metres
        Clearance of the open hand above the table (5 mm).
    n_generations : int
        CEM generations sharing the budget (5).
    elite_fraction : float
        Elite set size as a fraction of the population (0.2; at least 2).
    max_offset, max_standoff : float, metres
        Search-space bounds (:class:`~nearcontact.plan.space.SearchSpace`; default
        ``0.25 * max_radius`` and 2 cm).
    clearance : float, metres
        The placement backs the open hand off along its approach until every link is at
        least this far from the object (1 mm; :func:`~nearcontact.grasp.sampling.
        place_grasps`). ``min_standoff`` only moves the palm: under 2 mm / 0.05 rad of
        pose noise most perturbed pre-grasps that start in collision are distal finger
        links *beside* the object, 1 mm clear of it, and a larger ``clearance`` moves
        them away too -- at a price: on cylinder-m 5 mm cut the noisy starts in
        collision from 106 to 36 of 200 and the best expected eps from 0.124 to 0.006
        (no power grasp keeps the fingers that far from the object; docs/planning.md).
        Finite and > 0.
    collision_fails : bool
        ``expected-eps`` only: a noise variation whose open hand starts inside the object
        scores 0 (False: it is closed like any other, as the paper's labels and GraspIt!
        do; :class:`~nearcontact.plan.metrics.ExpectedEpsMetric`). Plans for execution
        under pose noise: the search then prefers pre-grasps with room around the
        fingers, not only in front of the palm. The full re-scoring uses it too.
    min_standoff : float, metres
        Lower bound of the searched standoff (0): the standoff is searched in
        ``[min_standoff, max(min_standoff, max_standoff)]``. The expected eps prefers
        the smallest standoff, which leaves the open hand 1 mm clear of the object; a
        bound above the execution's pose noise keeps a perturbed pre-grasp out of the
        object (at 2 mm / 0.05 rad of noise 26-30 % of the shake trials failed with
        ``initial_collision``). Finite and >= 0, else a ConfigurationError.
    restarts : int
        Independent CEM runs sharing ``budget`` evenly, pooled before the ranking (1;
        module docstring, "Restarts"). A share under 2 candidates per generation is a
        ConfigurationError.
    n_variations : int
        Noise variations per candidate during the search for ``expected-eps`` (32;
        :func:`~nearcontact.plan.metrics.search_noise`).
    rescore : int, optional
        Re-score this many of the best candidates with the full noise model (default 10
        for ``expected-eps``, 0 otherwise).
    noise : NoiseModel, optional
        The full noise model (default the paper's for the hand).
    mu : float
        Friction coefficient of the epsilon metrics (0.4).
    cnn_feature : {"sdf", "wedge"}, optional
        Refuse a ``cnn:`` checkpoint trained on another feature.
    distinct_distance, distinct_angle : float
        Near-duplicate suppression in the ranking (5 mm, 0.15 rad; 0 disables).
    min_contact_links : int
        A valid closing touches the object with at least this many links (1).
    preshape_bounds : dict, optional
        ``{coordinate: (low, high)}`` overrides of the pre-shape bounds
        (:func:`~nearcontact.plan.space.preshape_space`).
    physics_check : int
        Shake this many of the best ranked candidates in MuJoCo and rank the held ones
        first (0 = no check; :func:`~nearcontact.plan.shake.physics_check`). The shake
        test gets the plan's support: its table when the plan has one, else the free
        floating object (``ShakeConfig.support``).
    physics_trials : int
        Shake trials per checked candidate (1: the exact pose; more: seeded pose noise,
        2 mm and 0.05 rad, and the held fraction ranks).
    physics_options : dict, optional
        Further :class:`~nearcontact.sim.ShakeConfig` fields for the check (e.g.
        ``{"grip_force": 10.0}``).
    physics_diverse : float, radians
        0 (default): the check shakes the ``physics_check`` first ranked candidates.
        > 0: it shakes candidates whose approach directions differ pairwise by at least
        this angle, taken greedily down the ranking, filled up in rank order when fewer
        are found (:func:`~nearcontact.plan.shake.diverse_head`): the best ranked
        grasps are often one mode (on sphere-s all 30 checked were the same equatorial
        fingertip grasp, none held), so the check finds no held one to promote.
    """

    table_z: float | None = None
    table_clearance: float = 0.005
    n_generations: int = 5
    elite_fraction: float = 0.2
    max_offset: float | None = None
    max_standoff: float = 0.02
    n_variations: int = 32
    rescore: int | None = None
    noise: object = None
    mu: float = 0.4
    cnn_feature: str | None = None
    distinct_distance: float = 0.005
    distinct_angle: float = 0.15
    min_contact_links: int = 1
    preshape_bounds: dict | None = None
    physics_check: int = 0
    physics_trials: int = 1
    physics_options: dict | None = None
    min_standoff: float = 0.0
    clearance: float = 0.001
    collision_fails: bool = False
    restarts: int = 1
    physics_diverse: float = 0.0


def _options(options, kwargs) -> PlanOptions:
    names = {f.name for f in fields(PlanOptions)}
    bad = sorted(set(kwargs) - names)
    if bad:
        raise ConfigurationError(
            f"unknown plan_grasps option(s) {bad}; known: {', '.join(sorted(names))}"
        )
    base = options if options is not None else PlanOptions()
    if not isinstance(base, PlanOptions):
        raise ConfigurationError(f"options must be a PlanOptions, got {type(base).__name__}")
    return replace(base, **kwargs) if kwargs else base


def plan_grasps(
    hand,
    obj,
    metric="expected-eps",
    budget: int = 500,
    rng=None,
    *,
    table: bool = False,
    options: PlanOptions | None = None,
    **kwargs,
):
    """Plan grasps of ``hand`` on ``obj`` (module docstring).

    Parameters
    ----------
    hand : HandModel or str
        A hand model or a name / model file for :func:`~nearcontact.load_hand`.
    obj : str, trimesh.Trimesh or PreparedObject
        The object (object frame, metres; a name or file for
        :func:`~nearcontact.prepare_object`).
    metric : str or Metric
        ``"expected-eps"``, ``"epsilon"`` or ``"cnn:CKPT"`` (:mod:`nearcontact.plan.metrics`).
    budget : int
        Candidates evaluated by the search (placed, closed and scored); the re-scoring
        of the top ``rescore`` comes on top.
    rng : numpy.random.Generator or int, optional
        Random source of the search (an int seeds ``default_rng``; default seed 0).
    table : bool
        Keep grasps clear of a support plane under the object: the plane
        ``z = table_z`` (default the object's lowest vertex, where
        :func:`~nearcontact.shake_test` puts its table). ``table_z`` alone implies it.
    options : PlanOptions, optional
        Further settings; ``**kwargs`` override its fields (e.g. ``n_generations=3``,
        ``rescore=0``); an unknown name is a :class:`ConfigurationError`.

    Returns
    -------
    PlanResult
    """
    from ..geometry.prepared import prepare_object
    from ..hands.loading import load_hand
    from .result import PlanResult

    o = _options(options, kwargs)
    _check_args(budget, o.n_generations, o.elite_fraction, 0 if o.rescore is None else o.rescore)
    _check_options(o)
    budgets = _restart_budgets(int(budget), int(o.restarts), int(o.n_generations))
    if isinstance(hand, str):
        hand = load_hand(hand)
    if rng is None or isinstance(rng, (int, np.integer)):
        rng = np.random.default_rng(0 if rng is None else int(rng))
    elif not isinstance(rng, np.random.Generator):
        raise ConfigurationError(f"rng must be a numpy Generator or an int, got {rng!r}")
    obj = prepare_object(obj) if not hasattr(obj, "sdf") else obj
    table_z = o.table_z
    if table and table_z is None:
        table_z = float(np.asarray(obj.mesh.vertices)[:, 2].min())
    if table_z is not None and not np.isfinite(table_z):
        raise ConfigurationError(f"table_z must be a finite height in metres, got {table_z!r}")
    space = SearchSpace.for_grasp(
        hand, obj, max_offset=o.max_offset, max_standoff=o.max_standoff,
        min_standoff=o.min_standoff, table=table_z is not None,
        preshape_bounds=o.preshape_bounds,
    )  # fmt: skip
    m = make_metric(metric, hand, n_variations=o.n_variations, noise=o.noise, mu=o.mu,
                    cnn_feature=o.cnn_feature, collision_fails=o.collision_fails)  # fmt: skip
    rescore = (10 if m.name == "expected-eps" else 0) if o.rescore is None else o.rescore
    t0 = time.perf_counter()
    eval_kw = {
        "table_z": table_z,
        "table_clearance": o.table_clearance,
        "min_contact_links": o.min_contact_links,
        "clearance": float(o.clearance),
    }
    ev, allc, gens, restart, sched = _restarts(hand, obj, space, m, budgets, o, rng, eval_kw)
    ev["restart"] = restart
    t_search = time.perf_counter() - t0
    t1 = time.perf_counter()
    order, search_score, expected, full = _rank(
        hand, obj, m, ev, rescore, o.noise, o.mu, o.distinct_distance, o.distinct_angle
    )
    t_rescore = time.perf_counter() - t1
    physics = {"physics_check": 0}
    if o.physics_check:
        from .shake import physics_check

        order, ev["physics_held"], ev["physics_reason"], physics = physics_check(
            hand, obj, ev["T_object_hand"], ev["q0"], order, o.physics_check,
            trials=o.physics_trials, table_z=table_z, seed=int(rng.integers(2**31)),
            diverse=o.physics_diverse, **(o.physics_options or {}),
        )  # fmt: skip
    approach, roll = approach_roll(allc.R)
    return PlanResult(
        hand=hand.name,
        object=obj.name,
        metric=m.describe()["name"],
        metric_key=m.key,
        T_object_hand=ev["T_object_hand"],
        q0=ev["q0"],
        q=ev["q"],
        near_contact_q=ev["near_contact_q"],
        score=ev["score"],
        search_score=search_score,
        expected_eps=expected,
        eps=ev["eps"],
        eps_reason=ev["eps_reason"],
        reason=ev["reason"],
        generation=gens,
        approach=approach,
        roll=roll,
        offset=allc.offset,
        standoff=allc.standoff,
        preshape=allc.z,
        ranking=order,
        extras={k: v for k, v in ev.items() if k not in PlanResult.ARRAY_FIELDS and k[0] != "_"},
        meta={
            "budget": int(budget),
            **sched,
            "metric": m.describe(),
            "rescore": int(rescore),
            "rescore_metric": full.describe() if full is not None else None,
            "space": space.describe(),
            "preshape_names": list(space.preshape.names),
            "dof_names": list(hand.dof_names),
            "table_z": table_z,
            "table_clearance": o.table_clearance,
            "object_max_radius": float(obj.max_radius),
            "search_seconds": t_search,
            "rescore_seconds": t_rescore,
            "min_contact_links": int(o.min_contact_links),
            "clearance": float(o.clearance),
            **physics,
        },
        mesh=obj.mesh,
    )
