"""The CEM planner: validity reasons, ranking, table clearance, determinism, hands."""

from __future__ import annotations

import math

import numpy as np
import pytest

import nearcontact as nc
from nearcontact.conventions import look_at_transform
from nearcontact.errors import ConfigurationError
from nearcontact.grasp.paper_grasps import table_gap
from nearcontact.plan.metrics import EpsilonMetric
from nearcontact.plan.search import REASONS, PlanOptions, evaluate_candidates
from nearcontact.plan.space import Candidates, SearchSpace


def test_every_candidate_has_a_score_and_a_reason(small_plan):
    r = small_plan
    assert r.n_candidates == 36 and set(np.unique(r.generation)) == {0, 1, 2}
    assert set(r.reason) <= set(REASONS)
    bad = r.reason != "ok"
    assert np.all(r.score[bad] == 0.0)  # the failure value, never -1 or NaN
    assert np.all(np.isfinite(r.score))
    assert sum(r.rejected().values()) == int(bad.sum())
    # ranking: valid only, best first, distinct
    assert len(r) >= 3 and np.all(r.reason[r.ranking] == "ok")
    assert np.all(np.diff(r.score[r.ranking]) <= 0)
    # the closed epsilon is filled for every ranked grasp, and equals the score here
    np.testing.assert_array_equal(r.eps[r.ranking], r.score[r.ranking])
    assert np.all(np.isfinite(r.q[r.ranking]))


def test_later_generations_improve_on_the_first(small_plan):
    r = small_plan
    ok = r.reason == "ok"
    first = r.score[ok & (r.generation == 0)]
    later = r.score[ok & (r.generation > 0)]
    assert later.max() >= first.max()


def test_table_grasps_clear_the_table(small_plan, barrett, cylinder):
    r = small_plan
    z = float(cylinder.mesh.vertices[:, 2].min())
    assert r.meta["table_z"] == pytest.approx(z)
    i = r.ranking
    assert np.all(table_gap(barrett, r.T_object_hand[i], r.q0[i], z) >= 0.005 - 1e-9)
    assert np.all(table_gap(barrett, r.T_object_hand[i], r.q[i], z) >= 0.0)
    # open hand collision-free at the pre-grasp
    d = nc.close_hand(barrett, cylinder, r.T_object_hand[i], r.q0[i], record_trajectory=False)
    assert not d.initial_collision.any()


def test_same_seed_same_plan_other_seed_other_plan(barrett, cylinder, small_plan):
    again = nc.plan_grasps(barrett, cylinder, "epsilon", budget=12, rng=3, n_generations=1,
                           table=True)  # fmt: skip
    # the first generation (12 candidates) of the small plan is the same draw
    np.testing.assert_array_equal(again.T_object_hand, small_plan.T_object_hand[:12])
    other = nc.plan_grasps(barrett, cylinder, "epsilon", budget=4, rng=4, table=True)
    assert not np.allclose(other.T_object_hand, small_plan.T_object_hand[:4])


def test_crafted_invalid_candidates_get_their_reasons(barrett, cylinder):
    space = SearchSpace.for_grasp(barrett, cylinder)
    R = np.tile(np.diag([1.0, -1.0, -1.0]), (3, 1, 1))  # approach straight down
    c = Candidates(
        R,
        np.array([[0.5, 0.0], [0.0, 0.0], [0.0, 0.0]]),  # 0.5 m aside: misses the object
        np.array([0.0, 0.0, 0.0]),
        np.zeros((3, 1)),
    )
    c.R[2] = look_at_transform(np.zeros(3), [-1.0, 0.0, 0.0])[:3, :3]  # from the side
    ev = evaluate_candidates(barrett, cylinder, space, c, EpsilonMetric(), table_z=None)
    assert ev["reason"][0] == "missed" and ev["score"][0] == 0.0
    assert list(ev["reason"][1:]) == ["ok", "ok"] and np.all(np.isfinite(ev["q"][1:]))
    assert np.all(np.isnan(ev["q"][0]))
    # a table at the centre of mass: a side approach cannot back off above it
    ev = evaluate_candidates(barrett, cylinder, space, c, EpsilonMetric(), table_z=0.0)
    assert ev["reason"][2] == "table" and ev["score"][2] == 0.0


def test_expected_eps_rescoring_orders_the_head(barrett, cylinder):
    small = nc.NoiseModel.for_hand(barrett, n_translations=2, n_orientations=4, n_joint=4)
    r = nc.plan_grasps(barrett, cylinder, "expected-eps", budget=12, rng=1, n_generations=2,
                       n_variations=6, rescore=3, noise=small)  # fmt: skip
    head = r.ranking[:3]
    assert r.meta["rescore"] == 3 and r.meta["rescore_metric"]["n_variations"] == 12
    np.testing.assert_array_equal(r.score[head], r.expected_eps[head])
    assert np.all(np.diff(r.expected_eps[head]) <= 0)
    ref = nc.expected_epsilon(barrett, cylinder, r.T_object_hand[head[0]], r.q0[head[0]],
                              noise=small)  # fmt: skip
    assert r.expected_eps[head[0]] == pytest.approx(ref.mean, abs=1e-12)
    assert np.all(np.isnan(r.expected_eps[r.ranking[3:]]))


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"budget": 0}, "budget"),
        ({"budget": 5, "n_generations": 0}, "n_generations"),
        ({"budget": 5, "elite_fraction": 0.0}, "elite_fraction"),
        ({"budget": 5, "rng": "seed"}, "rng"),
        ({"budget": 5, "max_standoff": -1.0}, "max_standoff"),
        ({"budget": 5, "n_generation": 2}, "unknown plan_grasps option"),
        ({"budget": 5, "options": {"rescore": 1}}, "options must be a PlanOptions"),
        ({"budget": 5, "physics_check": -1}, "physics_check"),
        ({"budget": 5, "physics_check": 2, "physics_trials": 0}, "physics_trials"),
        ({"budget": 5, "physics_options": "noise"}, "physics_options"),
        ({"budget": 5, "restarts": 0}, "restarts must be an integer >= 1"),
        ({"budget": 5, "restarts": 2.0}, "restarts must be an integer"),
        ({"budget": 30, "restarts": 4}, "fewer than 2 per generation"),  # 7 < 2 x 5
        ({"budget": 5, "min_standoff": -0.001}, "min_standoff"),
        ({"budget": 5, "min_standoff": math.nan}, "min_standoff"),
        ({"budget": 5, "physics_diverse": -0.1}, "physics_diverse"),
        ({"budget": 5, "clearance": 0.0}, "clearance must be"),
        ({"budget": 5, "clearance": math.nan}, "clearance must be"),
        ({"budget": 5, "clearance": True}, "clearance must be"),
        ({"budget": 5, "physics_diverse": math.inf}, "physics_diverse"),
    ],
)
def test_bad_arguments_are_refused_before_work(barrett, cylinder, kw, match):
    with pytest.raises(ConfigurationError, match=match):
        nc.plan_grasps(barrett, cylinder, "epsilon", **kw)


@pytest.mark.parametrize("hand_name, obj_name", [("pr2", "cube-s"), ("shadow", "cylinder-m")])
def test_other_builtin_hands_plan(hand_name, obj_name):
    r = nc.plan_grasps(hand_name, obj_name, "epsilon", budget=16, rng=0, n_generations=2)
    assert r.hand == hand_name and len(r) >= 1
    assert r.preshape.shape[1] == (1 if hand_name == "pr2" else 3)
    assert np.all(r.reason[r.ranking] == "ok")


def test_a_hand_from_a_model_file_plans(shared):
    """The Barrett URDF of ../shared/hands with one grid (as tests/hands/test_urdf.py)."""
    urdf = shared("hands", "barrett_bh8", "bhand_model.urdf")
    c, s = math.cos(0.8988), math.sin(0.8988)
    grid = {"name": "f1_dist_side", "link": "finger_1_dist_link", "center": [-0.022, 0.023, 0.0],
            "x_axis": [0.008 * c, 0.008 * s, 0.0], "y_axis": [-0.024 * s, 0.024 * c, 0.0]}  # fmt: skip
    hand = nc.load_hand(urdf, grids={"resolution": [10, 10], "grid": [grid]})
    r = nc.plan_grasps(hand, "cylinder-m", "epsilon", budget=8, rng=0, n_generations=1)
    assert r.hand == hand.name and r.n_candidates == 8
    assert set(r.reason) <= set(REASONS)
    assert r.meta["space"]["preshape"]["kind"] == "generic"


PLAN_ARRAYS = ("T_object_hand", "q0", "q", "score", "search_score", "eps", "reason",
               "generation", "standoff", "ranking")  # fmt: skip


def test_default_new_options_are_the_plan_without_them(small_plan, barrett, cylinder):
    """``restarts=1``, ``min_standoff=0``, ``physics_diverse=0`` reproduce the plan bit for
    bit: the single run draws from the plan's rng itself (not a child stream), and its
    first generation is ``SearchSpace.sample`` on that rng, placed and closed."""
    o = PlanOptions(restarts=1, min_standoff=0.0, physics_diverse=0.0)
    r = nc.plan_grasps(barrett, cylinder, "epsilon", budget=36, rng=3, n_generations=3,
                       table=True, options=o)  # fmt: skip
    for k in PLAN_ARRAYS:
        np.testing.assert_array_equal(getattr(r, k), getattr(small_plan, k), err_msg=k)
    assert r.meta["restarts"] == 1 and r.meta["restart_budgets"] == [36]
    np.testing.assert_array_equal(r.extras["restart"], np.zeros(36))
    z = r.meta["table_z"]
    space = SearchSpace.for_grasp(barrett, cylinder, table=True)
    ev = evaluate_candidates(barrett, cylinder, space, space.sample(12, np.random.default_rng(3)),
                             EpsilonMetric(), table_z=z)  # fmt: skip
    np.testing.assert_array_equal(ev["T_object_hand"], r.T_object_hand[:12])
    np.testing.assert_array_equal(ev["score"], r.score[:12])


def test_restarts_pool_independent_runs_deterministically(barrett, cylinder):
    kw = {"budget": 25, "n_generations": 2, "table": True, "restarts": 2}
    a = nc.plan_grasps(barrett, cylinder, "epsilon", rng=np.random.default_rng(11), **kw)
    b = nc.plan_grasps(barrett, cylinder, "epsilon", rng=np.random.default_rng(11), **kw)
    assert a.n_candidates == 25  # pooled count == budget
    rs = a.extras["restart"]
    assert a.meta["restarts"] == 2 and a.meta["restart_budgets"] == [13, 12]
    assert np.sum(rs == 0) == 13 and np.sum(rs == 1) == 12
    for r in (0, 1):  # each restart is a whole CEM run: generations 0 and 1
        assert set(a.generation[rs == r]) == {0, 1}
    for k in PLAN_ARRAYS:
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    np.testing.assert_array_equal(a.extras["restart"], b.extras["restart"])
    # the ranking pools both runs, and the runs are different streams
    assert set(rs[a.ranking]) == {0, 1}
    assert not np.allclose(a.approach[rs == 0][:12], a.approach[rs == 1][:12])
    # ... both different from the single run on the same seed
    one = nc.plan_grasps(barrett, cylinder, "epsilon", rng=np.random.default_rng(11),
                         budget=13, n_generations=2, table=True)  # fmt: skip
    assert not np.allclose(one.approach, a.approach[:13])
    g = a.best(1)[0]
    assert g["restart"] == int(rs[a.ranking[0]])  # in the JSON grasps


def test_restart_budgets_share_the_budget(barrett, cylinder):
    r = nc.plan_grasps(barrett, cylinder, "epsilon", budget=31, rng=0, restarts=3)
    assert r.meta["restart_budgets"] == [11, 10, 10] and r.n_candidates == 31
    assert r.meta["population"] == 3  # the first restart's: ceil(11 / 5)
    # 2 per generation is the minimum share: 30 over 3 restarts of 5 generations is not
    with pytest.raises(ConfigurationError, match="raise budget to >= 30"):
        nc.plan_grasps(barrett, cylinder, "epsilon", budget=29, rng=0, restarts=3)


def test_min_standoff_keeps_the_pre_grasps_backed_off(barrett, cylinder):
    r = nc.plan_grasps(barrett, cylinder, "epsilon", budget=16, rng=2, n_generations=2,
                       table=True, min_standoff=0.008)  # fmt: skip
    assert r.meta["space"]["min_standoff"] == 0.008
    assert r.standoff.min() >= 0.008 and r.standoff.max() <= 0.02
    assert len(r) >= 1
    # the standoff is the back-off from the 1 mm-clear placement: the same candidates at
    # standoff 0 sit exactly that far further along the approach
    i = r.ranking
    space = SearchSpace.for_grasp(barrett, cylinder, table=True)
    c = Candidates(r.T_object_hand[i, :3, :3].copy(), r.offset[i], np.zeros(len(i)),
                   r.preshape[i])  # fmt: skip
    ev = evaluate_candidates(barrett, cylinder, space, c, EpsilonMetric(),
                             table_z=r.meta["table_z"])  # fmt: skip
    ok = ev["reason"] == "ok"
    assert ok.any()
    back = ev["T_object_hand"][ok, :3, 3] - r.T_object_hand[i[ok], :3, 3]
    np.testing.assert_allclose(back, r.approach[i[ok]] * r.standoff[i[ok], None], atol=1e-12)


def test_clearance_keeps_every_link_of_the_open_hand_that_far_from_the_object(barrett, cylinder):
    """``clearance``: the placement backs the open hand off until every link is at least
    that far from the object (measured here with the hand's own link distances), and the
    default 1 mm plan is the one ``clearance=0.001`` gives."""
    from nearcontact.grasp.closing import link_distances

    kw = {"budget": 12, "rng": 5, "n_generations": 2, "table": True}
    r5 = nc.plan_grasps(barrett, cylinder, "epsilon", clearance=0.005, **kw)
    assert r5.meta["clearance"] == 0.005
    i = r5.ranking
    assert len(i) >= 1
    # the standoff comes on top of the placement: undo it to test the placement itself
    T = r5.T_object_hand[i].copy()
    T[:, :3, 3] += r5.approach[i] * r5.standoff[i, None]
    d = link_distances(barrett, cylinder, T, r5.q0[i]).min(axis=1)
    assert d.min() >= 0.005 - 5e-4  # the back-off's tolerance (place_grasps)
    r1 = nc.plan_grasps(barrett, cylinder, "epsilon", clearance=0.001, **kw)
    r0 = nc.plan_grasps(barrett, cylinder, "epsilon", **kw)
    np.testing.assert_array_equal(r1.T_object_hand, r0.T_object_hand)
    np.testing.assert_array_equal(r1.ranking, r0.ranking)
