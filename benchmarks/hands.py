"""Forward-kinematics throughput of the built-in Shadow hand (link poses/s), JSON on stdout.

Method: ``--n`` (default 10,000) seeded uniform random configurations within the DOF
limits of ``load_hand("shadow")`` (20 DOF, 25 links). Each case runs once as warm-up
(JIT compilation excluded), then ``--repeats`` (default 5) timed runs; we report the
median and the min/max of ``n * n_links / seconds``. Cases:

* ``batched`` -- ``hand.forward_kinematics(q)`` on the whole ``(n, 20)`` batch (default
  numba backend, parallel over the batch);
* ``batched_numpy`` -- the same with the NumPy backend (one vectorised pass per joint);
* ``loop`` -- the reference: a Python loop calling ``hand.forward_kinematics(q[i])`` per
  configuration, timed on the first ``--loop-n`` (default 1,000) configurations.

The batched and loop results are checked equal (to 1e-12) before timing. Target
(issue 3): batched >= 20x the loop and >= 2 M link poses/s on 2 cores.

    python benchmarks/hands.py [--n 10000] [--repeats 5] [--loop-n 1000]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import numpy as np


def _time(fn, repeats):
    fn()  # warm-up
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _stats(seconds, poses):
    rates = [poses / s for s in seconds]
    return {
        "median_link_poses_per_s": statistics.median(rates),
        "min_link_poses_per_s": min(rates),
        "max_link_poses_per_s": max(rates),
        "median_seconds": statistics.median(seconds),
        "repeats": len(seconds),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--loop-n", type=int, default=1_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    import nearcontact.hands.model as model_mod
    from nearcontact import __version__, load_hand

    hand = load_hand("shadow")
    lo, hi = hand.dof_limits.T
    q = np.random.default_rng(args.seed).uniform(lo, hi, (args.n, hand.n_dof))
    n_loop = min(args.loop_n, args.n)

    batch = hand.forward_kinematics(q[:n_loop])
    loop = np.concatenate([hand.forward_kinematics(q[i]) for i in range(n_loop)])
    err = float(np.abs(batch - loop).max())
    if err > 1e-12:
        print(f"batched and loop FK disagree by {err}", file=sys.stderr)
        return 1

    results = {}
    results["batched"] = _stats(
        _time(lambda: hand.forward_kinematics(q), args.repeats), args.n * hand.n_links
    )
    saved = model_mod.FK_BACKEND
    try:
        model_mod.FK_BACKEND = "numpy"
        results["batched_numpy"] = _stats(
            _time(lambda: hand.forward_kinematics(q), args.repeats), args.n * hand.n_links
        )
    finally:
        model_mod.FK_BACKEND = saved

    def run_loop():
        for i in range(n_loop):
            hand.forward_kinematics(q[i])

    results["loop"] = _stats(_time(run_loop, args.repeats), n_loop * hand.n_links)
    results["loop"]["configurations"] = n_loop

    speedup = (
        results["batched"]["median_link_poses_per_s"] / results["loop"]["median_link_poses_per_s"]
    )
    out = {
        "benchmark": "hands.forward_kinematics",
        "hand": "shadow",
        "n_configurations": args.n,
        "n_links": hand.n_links,
        "n_dof": hand.n_dof,
        "seed": args.seed,
        "max_abs_diff_batched_vs_loop": err,
        "results": results,
        "speedup_vs_loop": speedup,
        "targets": {"speedup_vs_loop": 20.0, "link_poses_per_s": 2.0e6},
        "meets_targets": bool(
            speedup >= 20.0 and results["batched"]["median_link_poses_per_s"] >= 2.0e6
        ),
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
        },
        "nearcontact": __version__,
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
