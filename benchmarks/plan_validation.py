"""Physics validation of the grasp planner (issue 17, item 3): JSON + markdown.

For the Barrett on every object of ``--objects`` (default: the 7 paper objects of
``grasp/paper_grasps.py`` and two shapes the CNN never saw -- ``sphere-s``, the
training set holding no sphere at all, and a hexagonal prism written as a mesh file):

1. plan with ``--metric`` (default ``cnn:CKPT``), ``--budget`` candidates, table-aware
   (``table=True``: the shake test's table is at the object's lowest vertex; with
   ``--no-table`` without one, shaken on the free-floating object), ``--restarts R``
   independent CEM runs sharing the budget and standoffs from ``--min-standoff M``
   metres (``plan_grasps(restarts=R, min_standoff=M)``); ``--cache DIR`` keeps the
   plans (the search does not depend on the physics: a shake-only re-run re-uses them;
   the file name carries the restarts and minimum standoff when not the defaults);
2. with ``--check-physics K``, the planner's physics check
   (:func:`nearcontact.plan.shake.physics_check`, as ``plan_grasps(physics_check=K,
   physics_trials=--check-trials, physics_diverse=--check-diverse)``) re-ranks the
   plan: held grasps first; ``--check-diverse RAD`` shakes K grasps whose approach
   directions differ by >= RAD radians instead of the K best;
3. shake the metric's 10 best, the physics-checked 10 best and 10 random table-aware
   nominal grasps (:func:`~nearcontact.nominal_grasps`, top and side approaches, as
   datasets with physics draw them) with the default shake test: once at the exact pose
   and ``--trials`` times under pose noise (``--noise-xyz`` / ``--noise-rpy``), with
   seeds apart from the check's. The check saw the exact deterministic trial, so the
   checked grasps' exact-pose rate is circular; the perturbed rate is the one that counts;
4. the "true" expected epsilon (the paper's 1,430 variations, or ``--truth-variations``)
   of ``--n-truth`` planned candidates -- the 10 best and the rest spread evenly over the
   remaining ranking -- and the Spearman correlation of the planner's score with it,
   per object and pooled; also the correlation of the search's 32-variation estimate
   with the truth (how good a cheap proxy it is).

Targets: planned grasps held in >= 80 % of trials, and >= 2x the random grasps' rate.

    python benchmarks/plan_validation.py --metric expected-eps --out DIR [--budget 300]
        [--objects a,b,...] [--n-truth 12] [--check-physics 20 --check-trials 3]
        [--trials 5] [--cache DIR] [--no-table] [--grip-force N] [--quick]
        [--restarts R] [--check-diverse RAD] [--min-standoff M]
    python benchmarks/plan_validation.py --checkpoint CKPT --out DIR ...

``--n-truth 0`` skips the expected-epsilon truth (shake test only).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import machine  # noqa: E402

UNSEEN = ("sphere-s", "hexprism")


def _hexprism(out: Path) -> str:
    """A hexagonal prism (circumradius 28 mm, 80 mm tall), written as an STL file."""
    import trimesh

    path = out / "hexprism.stl"
    if not path.exists():
        trimesh.creation.cylinder(radius=0.028, height=0.08, sections=6).export(path)
    return str(path)


def _spearman(a, b) -> float:
    from scipy.stats import spearmanr

    a, b = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.ptp(a[ok]) == 0 or np.ptp(b[ok]) == 0:
        return float("nan")
    return float(spearmanr(a[ok], b[ok]).statistic)


def _auc(score, held) -> float:
    """Probability that a held grasp outscores a failed one (Mann-Whitney AUC)."""
    from scipy.stats import rankdata

    score, held = np.asarray(score, float), np.asarray(held, bool)
    ok = np.isfinite(score)
    score, held = score[ok], held[ok]
    n1, n0 = int(held.sum()), int((~held).sum())
    if n1 == 0 or n0 == 0:
        return float("nan")
    r = rankdata(score)
    return float((r[held].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def _scores_of(hand, obj, metric, T, q0) -> np.ndarray:
    """The planner metric's score of given pre-grasps (their own nominal closing)."""
    import nearcontact as nc
    from nearcontact.plan.metrics import Closed

    if not len(T):
        return np.zeros(0)
    res = nc.close_hand(hand, obj, T, q0, record_trajectory=False)
    closed = Closed(res.q, res.near_contact_q, res.contacts)
    return np.asarray(metric.score(hand, obj, T, q0, closed).value, dtype=float)


def _truth_indices(order, n_truth: int, n_best: int = 10) -> np.ndarray:
    head = list(order[:n_best])
    rest = order[n_best:]
    k = max(0, n_truth - len(head))
    if k and len(rest):
        head += list(rest[np.unique(np.linspace(0, len(rest) - 1, k).round().astype(int))])
    return np.asarray(head[:n_truth], dtype=np.int64)


def _plan(hand, name, obj, metric, args, rng_seed: int) -> dict:
    """The plan's arrays (re-used from ``--cache`` when there: the search does not depend on
    the physics, so a shake-only re-run need not re-plan)."""
    import nearcontact as nc

    # a plan with other search options is another plan (defaults: the old names)
    tag = "".join(t for t, _ in _search_options(args))
    path = (
        Path(args.cache) / f"{Path(name).stem}_{args.budget}_{rng_seed}{tag}.npz"
        if args.cache
        else None
    )
    if path is not None and path.exists():
        z = np.load(path, allow_pickle=False)
        return {k: z[k] for k in z.files} | {"cached": True}
    t0 = time.perf_counter()
    plan = nc.plan_grasps(hand, obj, metric, args.budget, rng_seed, table=not args.no_table,
                          rescore=0, restarts=args.restarts,
                          min_standoff=args.min_standoff,
                          clearance=args.clearance,
                          collision_fails=args.collision_fails)  # fmt: skip
    out = {
        "T_object_hand": plan.T_object_hand,
        "q0": plan.q0,
        "score": plan.score,
        "reason": plan.reason.astype(str),
        "ranking": plan.ranking,
        "restart": plan.extras["restart"],
        "rejected": np.array(json.dumps(plan.rejected())),
        "seconds": np.array(time.perf_counter() - t0),
    }
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **out)
    return out | {"cached": False}


def _shakes(hand, obj, T, q0, args, seed, support) -> dict:
    """Exact-pose trial and ``--trials`` perturbed re-trials (seeds apart from the check's)."""
    from nearcontact.plan.shake import shake_grasps

    kw = {"support": support} | ({} if args.grip_force is None else {"grip_force": args.grip_force})
    exact = shake_grasps(hand, obj.mesh, T, q0, trials=1, seed=seed, **kw)
    out = {"held": exact["held"][:, 0].tolist(), "reasons": exact["reasons"][:, 0].tolist()}
    if args.trials > 0:
        noisy = shake_grasps(hand, obj.mesh, T, q0, trials=args.trials, seed=seed + 500_000,
                             noise_xyz=args.noise_xyz, noise_rpy=args.noise_rpy, **kw)  # fmt: skip
        out |= {"noisy_held": noisy["held"].tolist(), "noisy_reasons": noisy["reasons"].tolist()}
    return out


def validate_object(hand, name, metric, args, rng_seed: int) -> dict:
    import nearcontact as nc
    from nearcontact.plan.metrics import ExpectedEpsMetric, search_noise
    from nearcontact.plan.shake import physics_check, shake_support

    obj = nc.prepare_object(name, hand_span=hand.span)
    table_z = None if args.no_table else float(np.asarray(obj.mesh.vertices)[:, 2].min())
    support = shake_support(table_z)
    plan = _plan(hand, name, obj, metric, args, rng_seed)
    T_all, q_all, score, ranking = plan["T_object_hand"], plan["q0"], plan["score"], plan["ranking"]
    best = ranking[:10]
    t0 = time.perf_counter()
    planned = _shakes(hand, obj, T_all[best], q_all[best], args, rng_seed, support)
    checked, check_info = None, None
    if args.check_physics:  # the planner's physics check (plan_grasps physics_check=K)
        order, frac, _, check_info = physics_check(
            hand, obj, T_all, q_all, ranking, args.check_physics, trials=args.check_trials,
            table_z=table_z, seed=rng_seed + 100_000, diverse=args.check_diverse,
            **({} if args.grip_force is None else {"grip_force": args.grip_force}),
        )  # fmt: skip
        cb = order[:10]
        checked = _shakes(hand, obj, T_all[cb], q_all[cb], args, rng_seed + 1, support)
        checked |= {"index": cb.tolist(), "check_held": frac[cb].tolist(),
                    "score": score[cb].tolist()}  # fmt: skip
    try:
        nom = nc.nominal_grasps(hand, obj, 10, rng_seed, approaches=("top", "side"),
                                table_z=table_z)  # fmt: skip
    except nc.NearContactError as exc:  # recorded, not hidden: no random baseline
        print(f"{name}: no random nominal grasps ({exc})", file=sys.stderr)
        nom = nc.nominal_grasps(hand, obj, 0, rng_seed)
    random = _shakes(hand, obj, nom.T_object_hand, nom.q0, args, rng_seed + 2, support)
    t_shake = time.perf_counter() - t0
    random_score = _scores_of(hand, obj, metric, nom.T_object_hand, nom.q0)
    idx = _truth_indices(ranking, args.n_truth)
    t0 = time.perf_counter()
    T_i, q_i = T_all[idx], q_all[idx]
    truth = ExpectedEpsMetric(search_noise(hand, args.truth_variations)).score(hand, obj, T_i, q_i)
    proxy = ExpectedEpsMetric(search_noise(hand, 32)).score(hand, obj, T_i, q_i)
    t_truth = time.perf_counter() - t0
    rate = lambda h: float(np.mean(h)) if np.size(h) else float("nan")  # noqa: E731
    return {
        "object": name,
        "unseen": name in UNSEEN or Path(name).stem in UNSEEN,
        "support": support,
        "n_candidates": int(len(plan["reason"])),
        "n_valid": int(np.sum(plan["reason"] == "ok")),
        "rejected": json.loads(str(plan["rejected"])),
        "plan_cached": plan["cached"],
        "planned_restart": _restart_of(plan, best),
        "planned_held": planned["held"],
        "planned_reasons": planned["reasons"],
        "planned_rate": rate(planned["held"]),
        "planned_noisy_held": planned.get("noisy_held", []),
        "planned_noisy_reasons": planned.get("noisy_reasons", []),
        "planned_noisy_rate": rate(planned.get("noisy_held", [])),
        "checked": checked,
        "check_info": check_info,
        "checked_rate": rate(checked["held"]) if checked else float("nan"),
        "checked_noisy_rate": rate(checked.get("noisy_held", [])) if checked else float("nan"),
        "random_held": random["held"],
        "random_reasons": random["reasons"],
        "random_rate": rate(random["held"]),
        "random_noisy_held": random.get("noisy_held", []),
        "random_noisy_reasons": random.get("noisy_reasons", []),
        "random_noisy_rate": rate(random.get("noisy_held", [])),
        "planned_score": score[best].tolist(),
        "random_score": random_score.tolist(),
        "truth_index": idx.tolist(),
        "truth_score": score[idx].tolist(),
        "truth_expected_eps": truth.value.tolist(),
        "truth_proxy32": proxy.value.tolist(),
        "truth_variations": int(search_noise(hand, args.truth_variations).n_variations),
        "spearman_score_truth": _spearman(score[idx], truth.value),
        "spearman_proxy32_truth": _spearman(proxy.value, truth.value),
        "seconds": {"plan": float(plan["seconds"]), "shake": t_shake, "truth": t_truth},
    }


def _restart_of(plan, idx) -> list:
    """The restart each of the candidates ``idx`` came from (``[]``: a cached plan from
    before restarts, which was one run)."""
    r = plan.get("restart")
    return [] if r is None else np.asarray(r)[idx].astype(int).tolist()


def _frac(held) -> str:
    return f"{int(np.sum(held))}/{int(np.size(held))}" if np.size(held) else "--"


def _search_options(args) -> list[tuple[str, str]]:
    """``(cache-name tag, report text)`` of each search option not at its default: the
    one list that both names a cached plan and describes the search in the report."""
    opts = [
        (args.restarts != 1, f"_r{args.restarts}", f"{args.restarts} restarts sharing it"),
        (bool(args.min_standoff), f"_s{args.min_standoff * 1000:g}mm",
         f"standoff >= {args.min_standoff * 1000:g} mm"),
        (args.clearance != 0.001, f"_c{args.clearance * 1000:g}mm",
         f"open hand placed {args.clearance * 1000:g} mm clear"),
        (args.collision_fails, "_cf", "noise variations starting in collision score 0"),
    ]  # fmt: skip
    return [(tag, text) for on, tag, text in opts if on]


def _search_text(args) -> str:
    return "".join(f"{text}; " for _, text in _search_options(args))


def _checked_text(args) -> str:
    if args.check_diverse:
        return f"{args.check_physics} grasps of approaches >= {args.check_diverse:g} rad apart"
    return f"the {args.check_physics} best"


def _markdown(rows, summary, args) -> str:
    lines = [
        f"Metric `{args.metric_label}`, budget {args.budget} candidates per object, "
        f"{'without a table (free-floating object)' if args.no_table else 'table-aware'}; "
        f"{_search_text(args)}"
        f"physics check of {_checked_text(args)} x {args.check_trials} trial(s); "
        f"shaken: the exact pose once, plus {args.trials} perturbed re-trial(s) "
        f"({args.noise_xyz * 1000:g} mm, {args.noise_rpy:g} rad, seeds apart from the check's)"
        f"{'' if args.grip_force is None else f' at grip force {args.grip_force:g} N'}; truth = "
        f"expected epsilon over {rows[0]['truth_variations'] if rows else '?'} variations of "
        f"{args.n_truth} planned candidates per object.",
        "",
        "| object | unseen | metric top 10, exact | perturbed | checked top 10, exact | "
        "perturbed | random, exact | perturbed | Spearman(score, truth) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        c = r["checked"] or {}
        lines.append(
            f"| {Path(r['object']).stem} | {'yes' if r['unseen'] else ''} | "
            f"{_frac(r['planned_held'])} | {_frac(r['planned_noisy_held'])} | "
            f"{_frac(c.get('held', []))} | {_frac(c.get('noisy_held', []))} | "
            f"{_frac(r['random_held'])} | {_frac(r['random_noisy_held'])} | "
            f"{r['spearman_score_truth']:.2f} |"
        )
    s = summary
    lines += [
        "",
        "Held rates (all objects; paper objects; unseen):",
        "",
        "| grasps | exact pose | perturbed re-trials |",
        "|---|---|---|",
    ]
    for key, label in (("planned", "metric top 10"), ("checked", "physics-checked top 10"),
                       ("random", "random nominal")):  # fmt: skip
        lines.append(
            f"| {label} | {s[key + '_rate']:.0%}; {s['paper_' + key + '_rate']:.0%}; "
            f"{s['unseen_' + key + '_rate']:.0%} | {s[key + '_noisy_rate']:.0%}; "
            f"{s['paper_' + key + '_noisy_rate']:.0%}; {s['unseen_' + key + '_noisy_rate']:.0%} |"
        )
    lines += [
        "",
        f"Ratios to random: metric top 10 {s['ratio']:.2f}x exact, {s['ratio_noisy']:.2f}x "
        f"perturbed; physics-checked {s['checked_ratio']:.2f}x exact, "
        f"{s['checked_ratio_noisy']:.2f}x perturbed (the number that counts: the check saw "
        "the exact pose, the perturbed re-trials did not). Pooled Spearman(score, truth) "
        f"{s['spearman_pooled']:.2f} over {s['n_truth_total']} candidates; AUC of the score "
        f"for the exact shake outcome {s['auc_score_held']:.2f} over {s['n_shaken']} grasps.",
    ]
    return "\n".join(lines) + "\n"


def _rate(rows, key):
    held = [np.asarray(r[key]) for r in rows]
    n = sum(h.size for h in held)
    return float(sum(h.sum() for h in held) / n) if n else float("nan")


def _nanmean(values) -> float:
    v = np.asarray(values, dtype=float)
    return float(np.mean(v[np.isfinite(v)])) if np.isfinite(v).any() else float("nan")


def _summary(rows) -> dict:
    paper = [r for r in rows if not r["unseen"]]
    unseen = [r for r in rows if r["unseen"]]
    flat = []  # per row: the checked grasps' outcomes under the keys _rate reads
    for r in rows:
        c = r["checked"] or {}
        flat.append(r | {"_checked_held": c.get("held", []),
                         "_checked_noisy_held": c.get("noisy_held", [])})  # fmt: skip
    paper_f = [f for f in flat if not f["unseen"]]
    unseen_f = [f for f in flat if f["unseen"]]
    s_all, t_all, sc_shaken, held_shaken = [], [], [], []
    for r in rows:
        s_all += r["truth_score"]
        t_all += r["truth_expected_eps"]
        sc_shaken += list(r["planned_score"]) + list(r["random_score"])
        held_shaken += list(r["planned_held"]) + list(r["random_held"])
    summary = {}
    for key, col in (("planned", "planned"), ("checked", "_checked"), ("random", "random")):
        for sfx in ("", "_noisy"):
            for pre, sub in (("", flat), ("paper_", paper_f), ("unseen_", unseen_f)):
                summary[f"{pre}{key}{sfx}_rate"] = _rate(sub, f"{col}{sfx}_held")
    summary |= {
        "n_objects": len(rows),
        "n_paper": len(paper),
        "n_unseen": len(unseen),
        "spearman_pooled": _spearman(s_all, t_all),
        "spearman_mean": _nanmean([r["spearman_score_truth"] for r in rows]),
        "n_truth_total": len(t_all),
        "auc_score_held": _auc(sc_shaken, held_shaken),
        "n_shaken": len(held_shaken),
    }

    def ratio(a, b):
        return a / b if b > 0 else (math.inf if a > 0 else math.nan)

    for key, num, den in (
        ("ratio", "planned_rate", "random_rate"),
        ("ratio_noisy", "planned_noisy_rate", "random_noisy_rate"),
        ("checked_ratio", "checked_rate", "random_rate"),
        ("checked_ratio_noisy", "checked_noisy_rate", "random_noisy_rate"),
    ):
        summary[key] = ratio(summary[num], summary[den])
    return summary


def main(argv=None) -> int:
    from nearcontact.grasp.paper_grasps import PAPER_OBJECTS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None, help="Barrett GraspCNN (cnn:CKPT metric)")
    ap.add_argument("--metric", default=None, help="instead of cnn:CKPT, e.g. expected-eps")
    ap.add_argument("--out", required=True, help="directory for validation.json / .md")
    ap.add_argument("--objects", default=None, help="comma list (default: paper + unseen)")
    ap.add_argument("--budget", type=int, default=300)
    ap.add_argument("--n-truth", type=int, default=12)
    ap.add_argument("--truth-variations", type=int, default=None, help="default: the paper's")
    ap.add_argument(
        "--trials",
        type=int,
        default=0,
        help="perturbed re-trials per shaken grasp, besides the exact pose (0)",
    )
    ap.add_argument("--noise-xyz", type=float, default=0.002)
    ap.add_argument("--noise-rpy", type=float, default=0.05)
    ap.add_argument(
        "--check-physics",
        type=int,
        default=0,
        metavar="K",
        help="the planner's physics check of the K best (plan_grasps physics_check)",
    )
    ap.add_argument("--check-trials", type=int, default=1, help="trials per checked grasp (1)")
    ap.add_argument(
        "--check-diverse",
        type=float,
        default=0.0,
        metavar="RAD",
        help="the check shakes K grasps whose approaches differ by >= RAD (plan_grasps "
        "physics_diverse; 0: the K best)",
    )
    ap.add_argument(
        "--restarts", type=int, default=1, help="independent CEM runs sharing the budget (1)"
    )
    ap.add_argument(
        "--min-standoff",
        type=float,
        default=0.0,
        metavar="M",
        help="smallest searched standoff, metres (plan_grasps min_standoff; 0)",
    )
    ap.add_argument(
        "--collision-fails",
        action="store_true",
        help="expected-eps: noise variations starting in collision score 0 (plan_grasps)",
    )
    ap.add_argument(
        "--clearance",
        type=float,
        default=0.001,
        metavar="C",
        help="every link of the open hand placed C metres clear (plan_grasps clearance; 0.001)",
    )
    ap.add_argument(
        "--no-table",
        action="store_true",
        help="plan without a table, shake the free-floating object",
    )
    ap.add_argument("--cache", default=None, help="directory of cached plans (re-used)")
    ap.add_argument(
        "--grip-force", type=float, default=None, help="shake test (default: ShakeConfig's)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="smoke run: 1 object, tiny budget")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.metric is None:
        if not args.checkpoint:
            ap.error("give --checkpoint (the cnn metric) or --metric")
        args.metric = f"cnn:{args.checkpoint}"
    args.metric_label = "cnn:" + Path(args.checkpoint).name if args.checkpoint else args.metric
    if args.quick:  # 12 candidates per restart (restarts refuse < 2 per generation)
        args.budget, args.n_truth, args.truth_variations = 12 * max(1, args.restarts), 4, 16
        names = [args.objects.split(",")[0] if args.objects else "cylinder-m"]
    elif args.objects:
        names = [s.strip() for s in args.objects.split(",") if s.strip()]
    else:
        names = [*PAPER_OBJECTS, "sphere-s", "hexprism"]
    names = [_hexprism(out) if n == "hexprism" else n for n in names]

    import nearcontact as nc
    from nearcontact.plan.metrics import make_metric

    hand = nc.load_hand("barrett")
    metric = make_metric(args.metric, hand)
    rows = []
    for k, name in enumerate(names):
        r = validate_object(hand, name, metric, args, args.seed + k)
        rows.append(r)
        keys = ("object", "planned_rate", "planned_noisy_rate", "checked_rate",
                "checked_noisy_rate", "random_rate", "random_noisy_rate", "seconds")  # fmt: skip
        print(json.dumps({k: r[k] for k in keys}), flush=True)
    summary = _summary(rows)
    record = {
        "metric": args.metric,
        "budget": args.budget,
        "table": not args.no_table,
        "trials": args.trials,
        "noise_xyz": args.noise_xyz,
        "noise_rpy": args.noise_rpy,
        "check_physics": args.check_physics,
        "check_trials": args.check_trials,
        "check_diverse": args.check_diverse,
        "restarts": args.restarts,
        "min_standoff": args.min_standoff,
        "clearance": args.clearance,
        "collision_fails": args.collision_fails,
        "grip_force": args.grip_force,
        "n_truth": args.n_truth,
        "objects": rows,
        "summary": summary,
        "machine": machine(),
    }
    (out / "validation.json").write_text(json.dumps(record, indent=1, default=float))
    (out / "validation.md").write_text(_markdown(rows, summary, args))
    print(json.dumps({"summary": summary}, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
