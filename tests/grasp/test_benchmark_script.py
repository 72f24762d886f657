"""benchmarks/grasp.py runs end to end (it once called a helper that did not exist)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_grasp_benchmark_quick_with_reference_runs():
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    cmd = [sys.executable, str(ROOT / "benchmarks" / "grasp.py"), "--quick", "--rounds", "1"]
    cmd += ["--reference", str(ROOT / "src")]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    rec = json.loads(out)
    assert rec["machine"]["cpu_count"] >= 1
    assert rec["epsilon"]["3_contacts"]["decision_agrees"]
    assert rec["contact_models"]["12_contacts"]["per_contact_over_hard"] > 0
    assert rec["autograsp"]["closings_per_s"] > 0
    ref = rec["reference"]
    assert ref["same_result"] and len(ref["modules"]) == 1  # the same tree on both sides
    assert ref["ratio_wall_median"] > 0
