"""Planner metrics against independent references: nc.expected_epsilon, nc.epsilon,
and the checkpoint's own predict on features computed by hand."""

from __future__ import annotations

import numpy as np
import pytest

import nearcontact as nc
from nearcontact.errors import CheckpointError, ConfigurationError
from nearcontact.plan.metrics import (
    Closed,
    EpsilonMetric,
    ExpectedEpsMetric,
    closed_epsilon,
    make_metric,
    search_noise,
)


def _closed(hand, obj, T, q0):
    res = nc.close_hand(hand, obj, T, q0, record_trajectory=False)
    return Closed(res.q, res.near_contact_q, res.contacts)


@pytest.fixture(scope="module")
def grasps(small_plan):
    idx = small_plan.ranking[:3]
    assert len(idx) == 3
    return small_plan.T_object_hand[idx], small_plan.q0[idx]


def test_search_noise_keeps_the_paper_proportions(barrett):
    full = nc.NoiseModel.for_hand(barrett)
    n = search_noise(barrett, 32)
    assert 28 <= n.n_variations <= 36 and n.n_joint == 3
    assert n.translation_sigma.tolist() == full.translation_sigma.tolist()
    assert search_noise(barrett, None) == full and search_noise(barrett, 5000) == full
    pr2 = search_noise(nc.load_hand("pr2"), 32)
    assert pr2.n_joint == 0  # the paper's PR2 has no joint noise
    with pytest.raises(ConfigurationError):
        search_noise(barrett, 0)


def test_expected_eps_equals_nc_expected_epsilon(barrett, cylinder, grasps):
    T, q0 = grasps
    noise = search_noise(barrett, 12)
    m = ExpectedEpsMetric(noise, seed=5, batch_size=30)  # 2 candidates per closing batch
    sc = m.score(barrett, cylinder, T, q0, _closed(barrett, cylinder, T, q0))
    for i in range(len(T)):
        ref = nc.expected_epsilon(barrett, cylinder, T[i], q0[i], noise=noise,
                                  rng=np.random.default_rng(5))  # fmt: skip
        assert sc.value[i] == pytest.approx(ref.mean, abs=1e-12)
        assert sc.extra["eps_var"][i] == pytest.approx(ref.variance, abs=1e-12)
        assert sc.extra["n_force_closure"][i] == ref.n_force_closure
    assert np.any(sc.value > 0)


def test_collision_fails_scores_the_variations_that_start_in_collision_zero(
    barrett, cylinder, grasps
):
    """``collision_fails``: the mean over the variations with those that start inside the
    object set to 0 -- recomputed here from an independent closing of the same draws."""
    T, q0 = grasps
    noise = search_noise(barrett, 12)
    base = ExpectedEpsMetric(noise, seed=5).score(barrett, cylinder, T, q0)
    cf = ExpectedEpsMetric(noise, seed=5, collision_fails=True)
    got = cf.score(barrett, cylinder, T, q0)
    assert cf.describe()["collision_fails"] is True
    n_hit = 0
    for i in range(len(T)):
        Tv, Qv = noise.sample(T[i], q0[i], np.random.default_rng(5),
                              dof_limits=barrett.dof_limits)  # fmt: skip
        res = nc.close_hand(barrett, cylinder, Tv, Qv, record_trajectory=False)
        hit = np.asarray(res.initial_collision, dtype=bool)
        n_hit += int(hit.sum())
        eps, _ = closed_epsilon(cylinder, res.contacts, mu=0.4)
        assert base.value[i] == pytest.approx(eps.mean(), abs=1e-12)
        assert got.value[i] == pytest.approx(np.where(hit, 0.0, eps).mean(), abs=1e-12)
        if not hit.any():
            assert got.value[i] == base.value[i]
    # the planned pre-grasps sit 1 mm clear of the cylinder: some noisy draws start inside
    assert n_hit > 0
    assert np.any(got.value < base.value)


def test_epsilon_metric_equals_nc_epsilon(barrett, cylinder, grasps):
    T, q0 = grasps
    closed = _closed(barrett, cylinder, T, q0)
    sc = EpsilonMetric().score(barrett, cylinder, T, q0, closed)
    for i, c in enumerate(closed.contacts):
        ref = nc.epsilon(c.points, c.normals, center=cylinder.center_of_mass,
                         torque_scale=1.0 / cylinder.max_radius)  # fmt: skip
        assert sc.value[i] == pytest.approx(ref.value, abs=1e-12)
        assert sc.extra["eps_reason"][i] == ref.reason


def test_unknown_metric_and_missing_checkpoint(barrett, tmp_path):
    with pytest.raises(ConfigurationError, match="unknown metric"):
        make_metric("eps-mean", barrett)
    with pytest.raises(CheckpointError, match="does not exist"):
        make_metric(f"cnn:{tmp_path / 'none.pt'}", barrett)


# --------------------------------------------------------------------------- the CNN
torch = pytest.importorskip("torch")


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """Tiny real checkpoints: 7 grids (the Barrett's) and 2 grids (the PR2's)."""
    from nearcontact.learn.checkpoints import save_result
    from nearcontact.learn.datasets import make_synthetic_table
    from nearcontact.learn.train import TrainConfig, train_model

    d = tmp_path_factory.mktemp("ck")
    cfg = TrainConfig(epochs=1, batch_size=32, conv_channels=(4, 8, 8), hidden=16,
                      num_threads=1, seed=0)  # fmt: skip
    out = {}
    for name, G, hand in (("b7", 7, "barrett"), ("p2", 2, "pr2"), ("anon7", 7, None)):
        res = train_model(make_synthetic_table(64, G, seed=1), None, cfg, progress=False)
        out[name] = save_result(d / f"{name}.pt", res, {"hand": hand})
    mlp_cfg = TrainConfig(epochs=1, batch_size=32, hidden=16, num_threads=1, seed=0, model="mlp")
    res = train_model(make_synthetic_table(64, 7, seed=1), None, mlp_cfg, progress=False)
    out["mlp"] = save_result(d / "mlp.pt", res, {"hand": "barrett"})
    return out


def test_cnn_scores_are_the_checkpoint_prediction_at_near_contact(
    barrett, cylinder, grasps, checkpoints
):
    T, q0 = grasps
    closed = _closed(barrett, cylinder, T, q0)
    m = make_metric(f"cnn:{checkpoints['b7']}", barrett)
    assert m.feature == "sdf" and m.key == "cnn_sdf"
    sc = m.score(barrett, cylinder, T, q0, closed)
    ck = nc.load_checkpoint(checkpoints["b7"])
    f = nc.signed_distance_feature(barrett, cylinder.sdf, T, closed.near_contact_q)
    np.testing.assert_array_equal(sc.value, ck.predict(f)["eps_mean"])
    # the near-contact configuration matters: the open hand gives other features
    f_open = nc.signed_distance_feature(barrett, cylinder.sdf, T, q0)
    assert not np.array_equal(f, f_open)


def test_mismatched_checkpoints_are_refused(barrett, checkpoints):
    with pytest.raises(CheckpointError, match="trained on hand 'pr2'"):
        make_metric(f"cnn:{checkpoints['p2']}", barrett)
    with pytest.raises(CheckpointError, match="feature is 'sdf', expected 'wedge'"):
        make_metric(f"cnn:{checkpoints['b7']}", barrett, cnn_feature="wedge")
    with pytest.raises(CheckpointError, match="needs a GraspCNN"):
        make_metric(f"cnn:{checkpoints['mlp']}", barrett)
    # no recorded hand: accepted when the input shape fits the hand's grids ...
    assert make_metric(f"cnn:{checkpoints['anon7']}", barrett).feature == "sdf"
    # ... refused when it does not (7 grids for the PR2's 2)
    with pytest.raises(CheckpointError, match="do not fit hand 'pr2'"):
        make_metric(f"cnn:{checkpoints['anon7']}", nc.load_hand("pr2"))
