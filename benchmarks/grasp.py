"""Grasp benchmarks (JSON on stdout).

Sections (one function each; ``main`` runs them and prints one JSON document):

* ``bench_epsilon`` -- :func:`nearcontact.grasp.quality.epsilon` against a plain
  ``scipy.spatial.ConvexHull(wrenches)`` + ``min(-offset)`` implementation on the
  same wrenches, in the same run, for 3 / 6 / 12 contacts (8 cone edges, mu 0.4).
  Method: seeded random grasps on a 6 x 10 x 16 cm box (contacts on the faces, inward
  normals tilted by N(0, 0.1) rad); the two implementations are timed interleaved,
  ``repeats`` times over the whole set after a warm-up, and the median ms per call is
  reported with the spread (min/max over repeats); values are compared to 1e-9
  relative (force closure) and on the force-closure decision. Figures are given for
  all grasps and for the force-closure ones only (no early exit helps those).

* ``bench_contact_models`` -- the cost of the label's contact models on the same box
  grasps (3 / 6 / 12 contacts): ms per :func:`~nearcontact.grasp.quality.epsilon` with
  hard contacts at mu 0.4 (the reference, same run), all soft at 0.4, and per contact
  (the ``auto`` model of the PR2: half the contacts soft at mu 1.0, half hard at 0.4);
  medians of interleaved repeats and the ratio to hard.
* ``bench_autograsp`` -- batched Barrett auto-grasp throughput (closings/s).
* ``bench_expected_epsilon`` -- expected epsilon over the paper's 1,430 variations.
* ``bench_self_collision`` -- closings/s with hand self-collision on (the default) and
  off, interleaved in the same run: the Barrett auto-grasp workload and Shadow power
  grasps (nominal grasps of sphere-m), median of the rounds and of the per-round
  ratios on / off.
* ``reference`` (with ``--reference SRC``) -- ``bench_autograsp``'s closings/s of this
  tree against another source tree (e.g. an earlier commit's ``src``), measured in the
  same run: ``rounds`` alternating subprocesses (reference, this, reference, this, ...;
  each one warm-up and the timed repeats), the median closings/s of each side and the
  median of the per-round ratios this / reference. Target: within 5 % (>= 0.95). The
  numba cache of each tree is filled by its first round's warm-up.

Run: ``python benchmarks/grasp.py [--quick] [--reference SRC [--rounds N]
[--only-reference] | --only-self-collision]``. Load on a shared machine inflates the figures;
``machine.load_average_1min`` is recorded.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _common import machine  # noqa: E402

HALF = np.array([0.03, 0.05, 0.08])  # box half extents, metres


def random_box_grasps(rng, n_contacts: int, count: int):
    """``count`` grasps of ``n_contacts`` contacts on a box, inward normals (object frame)."""
    out = []
    for _ in range(count):
        face = rng.integers(0, 3, size=n_contacts)
        sign = rng.choice([-1.0, 1.0], size=n_contacts)
        p = rng.uniform(-1, 1, size=(n_contacts, 3)) * HALF
        p[np.arange(n_contacts), face] = sign * HALF[face]
        n = np.zeros((n_contacts, 3))
        n[np.arange(n_contacts), face] = -sign
        n += rng.normal(scale=0.1, size=n.shape)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        out.append((p, n))
    return out


def plain_epsilon(W: np.ndarray) -> float:
    """The reference: full qhull hull of the wrenches, min(-offset); -inf on qhull error."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return float(np.min(-ConvexHull(W).equations[:, -1]))
    except QhullError:
        return -np.inf


def _time_set(fn, items, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for it in items:
            fn(it)
        times.append((time.perf_counter() - t0) / len(items) * 1e3)
    return times


def bench_epsilon(quick: bool = False, seed: int = 0) -> dict:
    from nearcontact.grasp.quality import epsilon, grasp_wrenches, graspit_torque_scale

    corners = np.array(np.meshgrid(*[[-h, h] for h in HALF])).reshape(3, -1).T
    center = np.zeros(3)
    ts = graspit_torque_scale(corners, center)
    rng = np.random.default_rng(seed)
    count = 10 if quick else 30
    repeats = 3 if quick else 5
    results = {}
    for n_contacts in (3, 6, 12):
        # a pool from which "all" takes the first `count` grasps and "force_closure_only"
        # the first `count` force-closure ones (3 contacts rarely close on a box)
        pool = random_box_grasps(rng, n_contacts, (20 if n_contacts == 3 else 2) * count)
        W = [grasp_wrenches(p, n, center=center, torque_scale=ts).reshape(-1, 6) for p, n in pool]
        ref = np.array([plain_epsilon(w) for w in W])
        fc_ref = ref > 1e-12 * np.array([np.abs(w).max() for w in W])
        fc_idx = np.flatnonzero(fc_ref)[:count]
        ours = [epsilon(p, n, center=center, torque_scale=ts) for p, n in pool]
        fc_ours = np.array([r.force_closure for r in ours])
        val = np.array([r.value for r in ours])
        rel = np.abs(val[fc_ref] - ref[fc_ref]) / ref[fc_ref] if fc_ref.any() else np.zeros(0)
        entry = {
            "grasps_compared": len(pool),
            "force_closure_compared": int(fc_ref.sum()),
            "decision_agrees": bool(np.array_equal(fc_ref, fc_ours)),
            "max_rel_error": float(rel.max()) if rel.size else 0.0,
        }
        for label, sel in (
            ("all", np.arange(count)),
            ("force_closure_only", fc_idx),
        ):
            if sel.size == 0:
                continue
            g = [pool[i] for i in sel]
            w = [W[i] for i in sel]
            epsilon(*g[0], center=center, torque_scale=ts)  # warm-up
            t_plain, t_ours = [], []
            for _ in range(repeats):  # interleaved
                t_plain += _time_set(plain_epsilon, w, 1)
                t_ours += _time_set(
                    lambda pn: epsilon(pn[0], pn[1], center=center, torque_scale=ts), g, 1
                )
            mp, mo = float(np.median(t_plain)), float(np.median(t_ours))
            entry[label] = {
                "grasps_timed": int(len(sel)),
                "plain_convexhull_ms": mp,
                "plain_spread_ms": [float(min(t_plain)), float(max(t_plain))],
                "epsilon_ms": mo,
                "epsilon_spread_ms": [float(min(t_ours)), float(max(t_ours))],
                "speedup": mp / mo,
            }
        results[f"{n_contacts}_contacts"] = entry
    return {"method": "median of interleaved repeats, ms per call, same wrenches", **results}


def _barrett_cage_setup(n, seed):
    """n noise variations of a Barrett power grasp of sphere-s (every variation closes
    onto the object) -- the auto-grasp / expected-epsilon workload."""
    import nearcontact as nc
    from nearcontact.conventions import invert_transform, make_transform
    from nearcontact.grasp.noise import NoiseModel

    hand = nc.load_hand("barrett")
    obj = nc.prepare_object("sphere-s")
    T0 = invert_transform(make_transform(None, [0.0, 0.0, 0.05]))
    m = NoiseModel.for_hand("barrett", n_translations=20, n_orientations=max(n // 20, 1), n_joint=0)
    T, q = m.sample(T0, hand.open_configuration(), np.random.default_rng(seed), hand.dof_limits)
    return hand, obj, T0, T[:n], q[:n]


def _self_collision_kwargs(close_hand, self_collision) -> dict:
    """``close_hand`` keywords for ``self_collision`` (None: the tree's default); a tree from
    before self-collision takes no such keyword and has none."""
    if self_collision is None or "self_collision" not in inspect.signature(close_hand).parameters:
        return {}
    return {"self_collision": bool(self_collision)}


def bench_autograsp(quick: bool = False, seed: int = 0, self_collision=None) -> dict:
    """Batched Barrett auto-grasp throughput (closings/s), target >= 2,000 on 2 cores.

    Method: 2,000 (quick: 400) seeded noise variations (paper noise model, Barrett
    sigmas) of a power grasp of sphere-s, closed in one batch by ``close_hand`` with
    the default contact merging and without trajectory recording; warm-up call first
    (JIT, cached link/object structures), then the median of ``repeat`` runs.
    ``self_collision``: None runs the library default (on since issue 14); the
    ``--reference`` comparison passes False, so that both trees close with the same
    semantics (a tree from before issue 14 has no self-collision; its cost is
    ``bench_self_collision``'s).
    """
    from nearcontact.grasp.closing import close_hand

    n = 400 if quick else 2000
    hand, obj, _, T, q = _barrett_cage_setup(n, seed)
    kw = _self_collision_kwargs(close_hand, self_collision)
    close_hand(hand, obj, T[:20], q[:20], **kw)  # warm-up: JIT + cached structures
    walls, cpus, res = [], [], None
    for _ in range(2 if quick else 3):
        c0, t0 = time.process_time(), time.perf_counter()
        res = close_hand(hand, obj, T, q, record_trajectory=False, **kw)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    walls.sort()
    med = walls[len(walls) // 2]
    n_contact = int(np.sum([len(c) > 0 for c in res.contacts]))
    return {
        "method": "median wall time of repeated batched close_hand calls after a warm-up",
        "hand": "barrett",
        "object": "sphere-s",
        "n_grasps": n,
        "median_s": med,
        "spread_s": [walls[0], walls[-1]],
        "cpu_s_median": sorted(cpus)[len(cpus) // 2],
        "closings_per_s": n / med,
        "target_closings_per_s": 2000,
        "iterations": int(res.n_iterations),
        "grasps_with_contacts": n_contact,
        "self_collision": kw.get("self_collision", "default"),
    }


def bench_expected_epsilon(quick: bool = False, seed: int = 0) -> dict:
    """Expected epsilon over the paper's 1,430 variations of one Barrett grasp, target
    <= 5 s (closing + epsilon of every variation; warm-up on a small noise model).
    Wall and CPU (``time.process_time``, all threads) seconds; on a shared machine the
    CPU figure is the steadier one."""
    from nearcontact.grasp.noise import NoiseModel, expected_epsilon

    hand, obj, T0, _, _ = _barrett_cage_setup(20, seed)
    small = NoiseModel.for_hand("barrett", n_translations=2, n_orientations=2, n_joint=2)
    expected_epsilon(hand, obj, T0, noise=small)  # warm-up
    noise = NoiseModel.for_hand("barrett")
    if quick:
        noise = NoiseModel.for_hand("barrett", n_translations=5, n_orientations=16, n_joint=30)
    times, cpus, ee = [], [], None
    for _ in range(1 if quick else 3):
        c0, t0 = time.process_time(), time.perf_counter()
        ee = expected_epsilon(hand, obj, T0, noise=noise, rng=np.random.default_rng(seed))
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    times.sort()
    return {
        "method": "median wall time of expected_epsilon (close all variations + epsilon)",
        "n_variations": ee.n,
        "median_s": times[len(times) // 2],
        "spread_s": [times[0], times[-1]],
        "cpu_s_median": sorted(cpus)[len(cpus) // 2],
        "target_s": 5.0,
        "mean_epsilon": ee.mean,
        "variance": ee.variance,
        "force_closure": ee.n_force_closure,
    }


def _timed_close(hand, obj, T, q, self_collision):
    from nearcontact.grasp.closing import close_hand

    t0 = time.perf_counter()
    res = close_hand(hand, obj, T, q, record_trajectory=False, self_collision=self_collision)
    return time.perf_counter() - t0, res


def bench_self_collision(quick: bool = False, seed: int = 0) -> dict:
    """Closings/s with self-collision on and off, interleaved rounds in the same run
    (warm-up first), per workload: ``barrett`` (the ``bench_autograsp`` grasps) and
    ``shadow`` (nominal power grasps of sphere-m, fingers close side by side)."""
    import nearcontact as nc
    from nearcontact.grasp.sampling import nominal_grasps

    n_b = 400 if quick else 1000
    hand_b, obj_b, _, T_b, q_b = _barrett_cage_setup(n_b, seed)
    hand_s = nc.load_hand("shadow")
    obj_s = nc.prepare_object("sphere-m", hand_span=hand_s.span)
    g = nominal_grasps(hand_s, obj_s, 8 if quick else 24, np.random.default_rng(seed))
    workloads = {
        "barrett": (hand_b, obj_b, T_b, q_b),
        "shadow": (hand_s, obj_s, g.T_object_hand, g.q0),
    }
    rounds = 3 if quick else 5
    out = {"method": "interleaved on / off batched close_hand calls after a warm-up"}
    for name, (hand, obj, T, q) in workloads.items():
        for flag in (True, False):
            _timed_close(hand, obj, T[:4], q[:4], flag)  # warm-up: JIT, caches
        rate = {True: [], False: []}
        res = {}
        for _ in range(rounds):
            for flag in (True, False):
                dt, res[flag] = _timed_close(hand, obj, T, q, flag)
                rate[flag].append(len(T) / dt)
        ratio = [a / b for a, b in zip(rate[True], rate[False], strict=True)]
        on = res[True]
        out[name] = {
            "n_grasps": len(T),
            "rounds": rounds,
            "on_closings_per_s": float(np.median(rate[True])),
            "off_closings_per_s": float(np.median(rate[False])),
            "ratio_on_off_median": float(np.median(ratio)),
            "iterations_on": int(on.n_iterations),
            "iterations_off": int(res[False].n_iterations),
            "pairs": int(len(on.self_pairs)),
            "grasps_with_self_contact": int(on.self_contact.any(axis=1).sum()),
            "dofs_stopped_by_self_contact": int((on.stopped == "self_contact").sum()),
        }
    return out


def _child_autograsp(src: str, quick: bool, seed: int) -> dict:
    """One subprocess with ``src`` first on PYTHONPATH: its ``bench_autograsp`` figures."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([src, os.path.dirname(__file__)]))
    cmd = [sys.executable, __file__, "--autograsp-only", str(int(quick)), str(seed)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(out)


def bench_reference(src: str, rounds: int, quick: bool = False, seed: int = 0) -> dict:
    """Closings/s of this tree / the tree ``src``, alternating subprocesses in one run."""
    here = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")
    sides = {"reference": [], "this": []}
    for _ in range(rounds):
        sides["reference"].append(_child_autograsp(src, quick, seed))
        sides["this"].append(_child_autograsp(here, quick, seed))
    rate = {k: [x["closings_per_s"] for x in v] for k, v in sides.items()}
    cpu = {k: [x["n_grasps"] / x["cpu_s_median"] for x in v] for k, v in sides.items()}
    ratio = [t / r for t, r in zip(rate["this"], rate["reference"], strict=True)]
    ratio_cpu = [t / r for t, r in zip(cpu["this"], cpu["reference"], strict=True)]
    same = {(x["iterations"], x["grasps_with_contacts"]) for v in sides.values() for x in v}
    return {
        "method": "alternating subprocesses, median of per-round ratios this / reference",
        "reference_src": src,
        "this_src": here,
        "rounds": rounds,
        "reference_closings_per_s": rate["reference"],
        "this_closings_per_s": rate["this"],
        "reference_median": float(np.median(rate["reference"])),
        "this_median": float(np.median(rate["this"])),
        "ratio_wall_median": float(np.median(ratio)),
        "ratio_cpu_median": float(np.median(ratio_cpu)),
        "same_result": len(same) == 1,
        "target": "ratio within 5 % (>= 0.95)",
        "meets_target": float(np.median(ratio)) >= 0.95,
        "modules": sorted({x["nearcontact"] for v in sides.values() for x in v}),
    }


def bench_contact_models(quick: bool = False, seed: int = 0) -> dict:
    from nearcontact.grasp.contact_model import mattress_patch_radius
    from nearcontact.grasp.quality import epsilon, graspit_torque_scale

    corners = np.array(np.meshgrid(*[[-h, h] for h in HALF])).reshape(3, -1).T
    kw = dict(center=np.zeros(3), torque_scale=graspit_torque_scale(corners, np.zeros(3)))
    rng = np.random.default_rng(seed)
    count, repeats = (10, 3) if quick else (30, 5)
    tmu = 1.0 * 8 * mattress_patch_radius(1.5e6) / 15
    results = {}
    for n_contacts in (3, 6, 12):
        pool = random_box_grasps(rng, n_contacts, count)
        half = np.arange(n_contacts) % 2 == 0
        models = {
            "hard": {"mu": 0.4},
            "soft": {"mu": 0.4, "soft": True},
            "per_contact": {
                "mu": np.where(half, 1.0, 0.4),
                "soft": half,
                "torsional_mu": np.where(half, tmu, 0.0),
            },
        }
        times: dict[str, list] = {m: [] for m in models}
        for extra in models.values():  # warm-up
            epsilon(*pool[0], **kw, **extra)
        for _ in range(repeats):  # interleaved
            for m, extra in models.items():
                times[m] += _time_set(lambda pn, e=extra: epsilon(pn[0], pn[1], **kw, **e), pool, 1)
        med = {m: float(np.median(t)) for m, t in times.items()}
        results[f"{n_contacts}_contacts"] = {
            "grasps_timed": count,
            **{f"{m}_ms": v for m, v in med.items()},
            **{f"{m}_over_hard": med[m] / med["hard"] for m in ("soft", "per_contact")},
        }
    return {"method": "median of interleaved repeats, ms per call, same grasps", **results}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--autograsp-only"]:  # a child of --reference: one JSON line
        import nearcontact

        rec = bench_autograsp(quick=bool(int(argv[1])), seed=int(argv[2]), self_collision=False)
        print(json.dumps(rec | {"nearcontact": nearcontact.__file__}, default=float))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer grasps and repeats")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--reference",
        metavar="SRC",
        help="also compare the auto-grasp closings/s with this source tree (same run)",
    )
    ap.add_argument("--rounds", type=int, default=5, help="alternations with --reference (5)")
    ap.add_argument("--only-reference", action="store_true", help="skip the other sections")
    ap.add_argument(
        "--only-self-collision", action="store_true", help="only the self-collision section"
    )
    args = ap.parse_args(argv)
    report = {"benchmark": "grasp", "machine": machine()}
    if args.only_self_collision:
        report["self_collision"] = bench_self_collision(quick=args.quick, seed=args.seed)
    elif not args.only_reference:
        report["epsilon"] = bench_epsilon(quick=args.quick, seed=args.seed)
        report["contact_models"] = bench_contact_models(quick=args.quick, seed=args.seed)
        report["autograsp"] = bench_autograsp(quick=args.quick, seed=args.seed)
        report["expected_epsilon"] = bench_expected_epsilon(quick=args.quick, seed=args.seed)
        report["self_collision"] = bench_self_collision(quick=args.quick, seed=args.seed)
    if args.reference:
        report["reference"] = bench_reference(
            args.reference, args.rounds, quick=args.quick, seed=args.seed
        )
    json.dump(report, sys.stdout, indent=2, default=float)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
