"""MuJoCo shake-test benchmarks (JSON on stdout), issue 8 targets.

Sections:

* ``trial`` -- one full 15 s shake trial (close, lift 10 cm, +-0.5 rad at 0.5 Hz about the
  approach axis) of the BarrettHand on ``cylinder-m`` (the centred nominal grasp of the
  paper set, a successful hold: the trial runs to the end), at timestep 4 ms (the default)
  and 2 ms (the earlier default). Method: one untimed warm-up (scene compile, numba FK),
  then ``repeat`` timed trials; median wall seconds per trial (scene building excluded,
  reported apart) and median CPU seconds of the whole call (``time.process_time``: the
  honest figure on a shared machine), the spread, physics steps per second. Target:
  <= 1 s per trial.
* ``grasp_set`` -- an estimate for the paper's 572-grasp set with 2 workers: a seeded
  subset of the 588-grasp Barrett set (every ``stride``-th grasp, all 7 objects) is run
  through a 2-process pool, timed end to end (scene building included, trials stop early
  once decided, as they would in a dataset run), and extrapolated linearly:
  ``wall_subset * 572 / n_subset``. It is an extrapolation from a subset, not a full run;
  outcomes of the subset are reported too. Target: <= 600 s.

Run: ``python benchmarks/physics.py [--quick]``. Load on a shared machine inflates the
figures; ``machine.load_average_1min`` is recorded.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
try:
    from _common import machine
except ImportError:  # pragma: no cover

    def machine():
        return {"cpu_count": os.cpu_count()}


def _nominal_grasp(hand, name):
    import nearcontact
    from nearcontact.grasp.paper_grasps import paper_grasp_set

    mesh = nearcontact.load_object(name)
    gs = paper_grasp_set(hand, {name: mesh}, orientations=[("nominal", None, 0.0)])
    return mesh, gs.T_object_hand[gs.translation_index.tolist().index(4)]


def bench_trial(repeat: int, duration: float) -> dict:
    import nearcontact
    from nearcontact.grasp.physics import shake_test

    hand = nearcontact.load_hand("barrett")
    mesh, T = _nominal_grasp(hand, "cylinder-m")
    out = {}
    for dt in (0.004, 0.002):
        shake_test(hand, mesh, T, duration=duration, timestep=dt)  # warm-up
        walls, builds, steps, results, cpus = [], [], [], [], []
        for _ in range(repeat):
            c0 = time.process_time()
            r = shake_test(hand, mesh, T, duration=duration, timestep=dt, record_hz=0)
            cpus.append(time.process_time() - c0)
            walls.append(r.wall_time)
            builds.append(r.build_time)
            steps.append(r.n_steps)
            results.append(r)
        walls_sorted = sorted(walls)
        med = walls_sorted[len(walls) // 2]
        out[f"timestep_{dt * 1000:g}ms"] = {
            "seconds_per_trial_median": med,
            "seconds_per_trial_min": walls_sorted[0],
            "seconds_per_trial_max": walls_sorted[-1],
            "cpu_seconds_per_trial_median": sorted(cpus)[len(cpus) // 2],
            "default": dt == 0.004,
            "build_seconds_median": sorted(builds)[len(builds) // 2],
            "steps": steps[0],
            "simulated_seconds": results[0].sim_time,
            "steps_per_second": steps[0] / med,
            "outcome": results[0].reason,
            "slip_mm": results[0].slip_distance * 1000,
            "deterministic": len({(r.reason, r.slip_distance) for r in results}) == 1,
            "target_s": 1.0,
            "meets_target": med <= 1.0,
        }
    return {"hand": "barrett", "object": "cylinder-m", "duration_s": duration, **out}


def _run_one(args):
    hand_name, obj_name, T, q0 = args
    import nearcontact
    from nearcontact.grasp.physics import shake_test

    hand = nearcontact.load_hand(hand_name)
    t0 = time.perf_counter()
    r = shake_test(hand, obj_name, T, q0, record_hz=0)
    return r.reason, r.success, time.perf_counter() - t0, r.n_steps


def bench_grasp_set(stride: int, workers: int = 2) -> dict:
    import nearcontact
    from nearcontact.grasp.paper_grasps import paper_grasp_set

    hand = nearcontact.load_hand("barrett")
    t0 = time.perf_counter()
    gs = paper_grasp_set(hand)
    gen_s = time.perf_counter() - t0
    idx = np.arange(0, len(gs), stride)
    jobs = [("barrett", gs.object_names[i], gs.T_object_hand[i], gs.q0[i]) for i in idx]
    with ProcessPoolExecutor(workers) as pool:
        list(pool.map(_run_one, jobs[:workers]))  # warm the workers (imports, numba)
        t0 = time.perf_counter()
        res = list(pool.map(_run_one, jobs))
        wall = time.perf_counter() - t0
    reasons = {}
    for reason, _, _, _ in res:
        reasons[reason] = reasons.get(reason, 0) + 1
    per = [w for _, _, w, _ in res]
    est = wall * 572 / len(jobs)
    return {
        "grasp_set_size": len(gs),
        "generation_seconds": gen_s,
        "subset_size": len(jobs),
        "stride": stride,
        "workers": workers,
        "subset_wall_seconds": wall,
        "per_trial_seconds_mean": float(np.mean(per)),
        "per_trial_seconds_max": float(np.max(per)),
        "estimated_seconds_572_grasps": est,
        "estimate_method": "linear extrapolation of the subset's wall time (2-process pool)",
        "target_s": 600.0,
        "meets_target": est <= 600.0,
        "subset_outcomes": reasons,
        "subset_success_rate": float(np.mean([s for _, s, _, _ in res])),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="1 repeat, 4 s shake, small subset")
    args = ap.parse_args(argv)
    repeat, duration, stride = (1, 4.0, 98) if args.quick else (3, 15.0, 21)
    import mujoco

    record = {
        "benchmark": "physics",
        "machine": machine(),
        "mujoco": mujoco.__version__,
        "trial": bench_trial(repeat, duration),
        "grasp_set": bench_grasp_set(stride),
    }
    print(json.dumps(record, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
