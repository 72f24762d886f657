"""Training throughput of the paper's CNNs (samples/s), JSON on stdout.

Method: random float32 features of the paper's shapes (SDF ``(N, G, 20, 20)``,
wedge ``(N, G, 600, 20)``, G = 2 / 7 / 15 grids for PR2 / Barrett / Shadow), random
labels, the default model (conv 32-64-64, dense 128) and the paper's batch of 32,
``num_threads`` torch threads (default 2). Per case: one warm-up epoch, then
``--repeats`` timed runs of ``--epochs`` epochs through :func:`train_model`; we report
the median and spread of ``samples * epochs / seconds`` of the epoch loop (data
loading excluded, it happens once per fold). Target (issue 7): >= 2,000 samples/s
for the SDF model on 2 CPU cores.

    python benchmarks/learn.py [--n 2048] [--epochs 2] [--repeats 3] [--threads 2] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys

import numpy as np


def _table(n, g, feature, seed=0):
    rng = np.random.default_rng(seed)
    h = 20 if feature == "sdf" else 600
    t = {feature: rng.uniform(-0.02, 0.1, (n, g, h, 20)).astype(np.float32)}
    t["eps_mean"] = rng.uniform(0.0, 0.05, n)
    t["eps_var"] = rng.uniform(0.0, 1e-4, n)
    return t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2048)
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="SDF Barrett only")
    args = ap.parse_args(argv)

    import torch

    from nearcontact import __version__
    from nearcontact.learn.train import TrainConfig, train_model

    cases = [("sdf", 7)] if args.quick else [(f, g) for f in ("sdf", "wedge") for g in (2, 7, 15)]
    results = []
    for feature, g in cases:
        n = args.n if feature == "sdf" else max(256, args.n // 4)
        table = _table(n, g, feature)
        cfg = TrainConfig(epochs=1, feature=feature, num_threads=args.threads, seed=0)
        train_model(table, None, cfg, progress=False)  # warm-up
        rates = []
        for r in range(args.repeats):
            res = train_model(table, None, cfg.replace(epochs=args.epochs, seed=r), progress=False)
            rates.append(res.samples_per_s)
        results.append(
            {
                "feature": feature,
                "grids": g,
                "n_samples": n,
                "epochs": args.epochs,
                "samples_per_s_median": statistics.median(rates),
                "samples_per_s_min": min(rates),
                "samples_per_s_max": max(rates),
                "target_samples_per_s": 2000 if feature == "sdf" else None,
            }
        )
        print(f"{feature} G={g}: {statistics.median(rates):.0f} samples/s", file=sys.stderr)
    out = {
        "benchmark": "learn.train_throughput",
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "torch": torch.__version__,
            "nearcontact": __version__,
            "threads": args.threads,
        },
        "results": results,
    }
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
