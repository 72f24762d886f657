"""Dataset generation throughput, JSON on stdout.

Method
------
1. ``quick``: wall time of ``python -m nearcontact.cli generate quick --executor process
   --workers 2`` in a fresh subprocess (imports, JIT warm-up and writing included:
   "all-in"). Target (issue 6): <= 180 s on 2 cores.
2. Reduced ``paper`` preset, per hand: the paper's hands, objects and protocol with
   fewer variations (``--translations x --orientations + --joint`` per grasp; the PR2
   has no joint noise), ``--objects`` objects (every second of the paper's 15) and
   ``--per-object`` nominal grasps per object, one object per shard (as in ``paper``). For each hand, each executor
   (serial, process with 2 workers, Ray with 2 workers) generates the same dataset into
   a fresh directory, in one run; we report samples/s (samples / wall time of
   ``generate_dataset``, worker start-up included) and the speed-up over serial
   (target >= 1.7x), after checking that all three give byte-identical shards. The
   local Ray cluster is started once (its start-up time reported as ``ray_init_s``);
   process pools are started inside each timed run.
   A warm-up serial run of one shard per hand precedes the timings (numba caches).
3. Peak memory per worker: ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` measured by
   each task at its end (recorded in the manifest as ``worker_peak_rss_mb``); we
   report the maximum over tasks. Target <= 2 GB.

    python benchmarks/generate.py [--objects 6] [--per-object 2] [--translations 10]
                                  [--orientations 16] [--joint 40] [--hands barrett,pr2,shadow]
                                  [--skip-quick] [--skip-ray]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _quick(tmp: Path) -> dict:
    t0 = time.perf_counter()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "nearcontact.cli",
            "generate",
            "quick",
            "--out",
            str(tmp / "quick"),
            "--executor",
            "process",
            "--workers",
            "2",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        return {"error": proc.stderr[-2000:]}
    from nearcontact.data.store import open_dataset

    ds = open_dataset(tmp / "quick")
    return {
        "wall_s": round(wall, 2),
        "samples": len(ds),
        "per_hand": {h: len(ds.hand(h)) for h in ds.hands},
        "target_s": 180,
        "ok": wall <= 180,
        "worker_peak_rss_mb": max(s.get("worker_peak_rss_mb", 0) for s in ds.shards),
    }


def _reduced_paper(hand: str, args) -> dict:
    from nearcontact.data.config import load_config

    cfg = load_config("paper")
    raw = dict(cfg)
    raw["hands"] = [{"name": hand}]
    # every second object: all sizes and several shapes in a few objects
    raw["objects"] = [{"name": o["name"]} for o in cfg["objects"][::2][: args.objects]]
    raw["grasps"] = {**cfg["grasps"], "per_object": args.per_object}
    # one shard per object, as in the paper preset: a worker prepares each object once
    raw["shard"] = {**cfg["shard"], "grasps": args.per_object}
    raw["noise"] = {
        **cfg["noise"],
        "n_translations": args.translations,
        "n_orientations": args.orientations,
        "n_joint": args.joint,
    }
    raw["name"] = f"paper-reduced-{hand}"
    return raw


def _hashes(root: Path) -> dict:
    from nearcontact.data.store import sha256_file

    return {p.name: sha256_file(p) for p in sorted((root / "shards").glob("*.h5"))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", type=int, default=6)
    ap.add_argument("--per-object", type=int, default=2)
    ap.add_argument("--translations", type=int, default=10)
    ap.add_argument("--orientations", type=int, default=16)
    ap.add_argument("--joint", type=int, default=40)
    ap.add_argument("--hands", default="barrett,pr2,shadow")
    ap.add_argument("--skip-quick", action="store_true")
    ap.add_argument("--skip-ray", action="store_true")
    args = ap.parse_args(argv)

    import numpy as np

    from nearcontact import __version__
    from nearcontact.data.executors import THREAD_ENV
    from nearcontact.data.generate import generate_dataset

    out = {
        "benchmark": "generate",
        "version": __version__,
        "machine": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
        },
        "params": vars(args),
        "load_average_start": os.getloadavg(),
    }
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if not args.skip_quick:
            out["quick"] = _quick(tmp)
            print(json.dumps({"quick": out["quick"]}), file=sys.stderr)
        executors = [("serial", 1), ("process", 2)] + ([] if args.skip_ray else [("ray", 2)])
        if not args.skip_ray:  # one local cluster for all Ray runs; its start-up reported apart
            import ray

            t0 = time.perf_counter()
            ray.init(
                num_cpus=2,
                include_dashboard=False,
                log_to_driver=False,
                runtime_env={"env_vars": dict(THREAD_ENV)},
                _system_config={"worker_niceness": 0},  # as the executor's own local cluster
            )
            out["ray_init_s"] = round(time.perf_counter() - t0, 2)
        per_hand = {}
        peak = 0.0
        for hand in args.hands.split(","):
            raw = _reduced_paper(hand, args)
            warm = dict(
                raw,
                objects=raw["objects"][:1],
                noise={**raw["noise"], "n_translations": 1, "n_orientations": 2, "n_joint": 1},
            )
            generate_dataset(warm, tmp / f"warm-{hand}", progress=False)
            res, ref = {}, None
            for ex, w in executors:
                root = tmp / f"{hand}-{ex}"
                t0 = time.perf_counter()
                ds = generate_dataset(raw, root, executor=ex, workers=w, progress=False)
                wall = time.perf_counter() - t0
                h = _hashes(root)
                ref = ref or h
                peak = max([peak] + [s.get("worker_peak_rss_mb", 0) for s in ds.shards])
                res[ex] = {
                    "workers": w,
                    "wall_s": round(wall, 2),
                    "samples": len(ds),
                    "samples_per_s": round(len(ds) / wall, 2),
                    "identical_to_serial": h == ref,
                }
            s = res["serial"]["samples_per_s"]
            for ex in res:
                res[ex]["speedup"] = round(res[ex]["samples_per_s"] / s, 2)
            per_hand[hand] = res
            print(json.dumps({hand: res}), file=sys.stderr)
        if not args.skip_ray:
            ray.shutdown()
        out["reduced_paper"] = per_hand
        out["worker_peak_rss_mb"] = peak
        out["load_average_end"] = os.getloadavg()
        out["targets"] = {"quick_s": 180, "speedup": 1.7, "peak_rss_mb": 2048}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
