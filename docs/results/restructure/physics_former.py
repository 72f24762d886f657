"""Restructure-only physics speed (issue 13): the 4 ms trial of benchmarks/physics.py
(Barrett, cylinder-m nominal grasp, 4 s shake, warm-up then the median of 3), run with
PYTHONPATH on a tree. A tree with nearcontact.sim runs with the former contact settings
(grip 15 N, contact_timeconst 0.02, no no-slip, no speed limit: issue 17 changed the
defaults on purpose), a tree from before it (9f28931) with its own defaults, so both
simulate the same physics. argv: a label for the JSON line.

    for i in 1 2 3; do
      PYTHONPATH=/path/to/9f28931/src python physics_former.py ref
      PYTHONPATH=src python physics_former.py this
    done
"""

import importlib.util
import json
import sys
import time

import numpy as np

import nearcontact
from nearcontact.grasp.paper_grasps import paper_grasp_set

mode = sys.argv[1]

if importlib.util.find_spec("nearcontact.sim") is not None:
    from nearcontact.sim import shake_test

    kw = dict(grip_force=15.0, contact_timeconst=0.02, noslip_iterations=0, speed_limited=False)
else:
    from nearcontact.grasp.physics import shake_test

    kw = {}
hand = nearcontact.load_hand("barrett")
mesh = nearcontact.load_object("cylinder-m")
gs = paper_grasp_set(hand, {"cylinder-m": mesh}, orientations=[("nominal", None, 0.0)])
T = gs.T_object_hand[gs.translation_index.tolist().index(4)]
shake_test(hand, mesh, T, duration=4.0, timestep=0.004, **kw)
cpus, walls = [], []
for _ in range(3):
    c0 = time.process_time()
    r = shake_test(hand, mesh, T, duration=4.0, timestep=0.004, record_hz=0, **kw)
    cpus.append(time.process_time() - c0)
    walls.append(r.wall_time)
print(
    json.dumps(
        {
            "mode": mode,
            "steps": r.n_steps,
            "reason": r.reason,
            "slip": r.slip_distance,
            "cpu_sps": r.n_steps / float(np.median(cpus)),
            "wall_sps": r.n_steps / float(np.median(walls)),
        }
    )
)
