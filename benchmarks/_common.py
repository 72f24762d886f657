"""Shared helpers for the benchmarks: timing, machine metadata, JSON output.

Method: every measurement runs ``warmup`` untimed calls (JIT compilation, caches),
then ``repeat`` timed calls; we report the median wall time, the min/max spread
and the median process CPU time (all threads; ``cpu / wall`` shows how many cores
were actually used, which matters on shared machines). Inputs are seeded.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time


def measure(fn, repeat: int = 5, warmup: int = 1) -> dict:
    """Time ``fn()``: ``{median_s, min_s, max_s, cpu_median_s, runs}``."""
    for _ in range(warmup):
        fn()
    walls, cpus = [], []
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    walls.sort()
    cpus.sort()
    return {
        "median_s": walls[len(walls) // 2],
        "min_s": walls[0],
        "max_s": walls[-1],
        "cpu_median_s": cpus[len(cpus) // 2],
        "runs": repeat,
    }


def machine() -> dict:
    """Machine metadata recorded with every benchmark run."""
    import numpy as np

    info = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "numpy": np.__version__,
        "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        import numba

        info["numba"] = numba.__version__
        info["numba_threads"] = numba.get_num_threads()
    except ImportError:
        pass
    return info


def emit(record: dict) -> None:
    """Print one JSON object per line (JSON lines) and flush."""
    print(json.dumps(record, default=float), flush=True)
    sys.stdout.flush()


def rate(n: int, seconds: float) -> float:
    """Items per second."""
    return n / seconds if seconds > 0 else float("inf")
