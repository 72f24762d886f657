"""Top-level task functions for the executor tests (importable by spawned workers)."""

from __future__ import annotations

import os
import signal
from pathlib import Path


def square(x):
    return x * x, os.environ.get("OMP_NUM_THREADS")


def die_once(arg):
    """SIGKILL the worker the first time task ``x`` runs (marker file), then succeed."""
    marker_dir, x = arg
    marker = Path(marker_dir) / f"ran-{x}"
    if x == 1 and not marker.exists():
        marker.write_text("1")
        os.kill(os.getpid(), signal.SIGKILL)
    return x * 10


def fail_on_two(x):
    from nearcontact.errors import DatasetError

    if x == 2:
        raise DatasetError("task 2 failed on purpose")
    return x
