"""The mode-diverse physics check: which candidates it shakes, and its record in a plan."""

from __future__ import annotations

import math

import numpy as np
import pytest

import nearcontact as nc
from nearcontact.plan.shake import diverse_head


def _dirs(deg):
    """Unit approach directions in the x-y plane at the given azimuths (degrees)."""
    a = np.radians(np.asarray(deg, dtype=float))
    return np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)


def test_diverse_head_takes_new_directions_greedily_down_the_ranking():
    # candidates 0..5 at azimuths 0, 5, 40, 42, 90, 10 degrees; ranked 1, 0, 5, 3, 2, 4
    approach = _dirs([0, 5, 40, 42, 90, 10])
    order = np.array([1, 0, 5, 3, 2, 4])
    chosen, n = diverse_head(approach, order, 3, math.radians(30))
    # 1 (5 deg) taken; 0 and 5 within 30 deg of it; 3 (42 deg) taken; 2 within 2 deg of 3;
    # 4 (90 deg) taken -- returned in rank order
    assert n == 3 and chosen.tolist() == [1, 3, 4]
    # exactly the threshold counts as different (>=)
    chosen, n = diverse_head(_dirs([0, 30, 60]), [0, 1, 2], 3, math.radians(30))
    assert n == 3 and chosen.tolist() == [0, 1, 2]


def test_diverse_head_fills_with_the_best_remaining_in_rank_order():
    approach = _dirs([0, 5, 40, 42, 90, 10])
    order = np.array([1, 0, 5, 3, 2, 4])
    chosen, n = diverse_head(approach, order, 5, math.radians(30))
    # greedy: 1, 3, 4; filled by the best two remaining of the ranking, 0 and 5
    assert n == 3 and chosen.tolist() == [1, 0, 5, 3, 4]
    # one mode only: one taken, the rest is the plain head
    chosen, n = diverse_head(_dirs([0, 1, 2, 3]), [3, 2, 1, 0], 3, 0.5)
    assert n == 1 and chosen.tolist() == [3, 2, 1]


def test_diverse_head_without_an_angle_is_the_plain_head():
    rng = np.random.default_rng(0)
    approach = rng.normal(size=(20, 3))
    order = rng.permutation(20)[:15]
    for k in (0, 4, 15, 30):
        chosen, n = diverse_head(approach, order, k, 0.0)
        np.testing.assert_array_equal(chosen, order[:k])
        assert n == min(k, 15)
    # an angle no two directions reach (> pi): only the best is taken greedily
    chosen, n = diverse_head(approach, order, 4, 4.0)
    assert n == 1 and chosen.tolist() == order[:4].tolist()


def test_diverse_check_shakes_and_records_the_chosen_set(small_plan, barrett, cylinder):
    """``physics_diverse``: the same search as the small plan; the check shakes the
    :func:`diverse_head` of its ranking (here not its 4 first: two of them share an
    approach within 0.3 rad), records it in the meta and ranks by the unchanged rule."""
    pytest.importorskip("mujoco")
    want, n_div = diverse_head(small_plan.approach, small_plan.ranking, 4, 0.3)
    assert not np.array_equal(want, small_plan.ranking[:4])  # the test can tell them apart
    res = nc.plan_grasps(barrett, cylinder, "epsilon", budget=36, rng=3, n_generations=3,
                         table=True, physics_check=4, physics_diverse=0.3,
                         physics_options={"duration": 1.0})  # fmt: skip
    m = res.meta
    assert m["physics_chosen"] == want.tolist() and m["physics_n_diverse"] == n_div
    assert m["physics_diverse"] == 0.3 and m["physics_check"] == 4
    held = res.extras["physics_held"]
    shaken = np.flatnonzero(np.isfinite(held))
    assert sorted(shaken.tolist()) == sorted(want.tolist())
    ok = held[want] > 0
    rest = small_plan.ranking[~np.isin(small_plan.ranking, want)]
    head_ok = want[ok][np.lexsort((np.arange(len(want))[ok], -held[want][ok]))]
    np.testing.assert_array_equal(res.ranking, np.concatenate([head_ok, rest, want[~ok]]))
