"""Label transform, feature normalisation and table access."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from nearcontact.errors import DatasetError, InputShapeError
from nearcontact.learn.datasets import (
    FeatureNorm,
    LabelTransform,
    TableView,
    load_features,
    make_synthetic_table,
    success_labels,
    take,
)


def test_label_transform_inverse_and_standardisation():
    rng = np.random.default_rng(0)
    mu = rng.lognormal(np.log(0.01), 1.0, 500)
    mu[:20] = 0.0  # zero epsilon (no force closure)
    y = np.stack([mu, (0.3 * mu) ** 2], 1)
    lt = LabelTransform.fit(y)
    z = lt.forward(y)
    np.testing.assert_allclose(z.mean(0), 0.0, atol=1e-12)
    np.testing.assert_allclose(z.std(0), 1.0, atol=1e-12)
    np.testing.assert_allclose(lt.inverse(z), y, rtol=1e-10, atol=1e-15)
    # hand-computed forward for one sample
    expect = (np.log(y[5, 0] + 1e-4) - np.log(y[:, 0] + 1e-4).mean()) / np.log(y[:, 0] + 1e-4).std()
    assert z[5, 0] == pytest.approx(expect, rel=1e-12)
    lt2 = LabelTransform.from_dict(lt.to_dict())
    np.testing.assert_array_equal(lt2.forward(y), z)
    assert np.all(lt.inverse(np.full((1, 2), -50.0)) >= 0.0)  # clipped at 0


def test_label_transform_inverse_stays_within_the_training_labels():
    rng = np.random.default_rng(1)
    mu = rng.lognormal(np.log(0.01), 1.0, 300)
    mu[:30] = 0.0
    y = np.stack([mu, (0.3 * mu) ** 2], 1)
    lt = LabelTransform.fit(y)
    # an extrapolating model: z far outside the training range on both sides
    out = lt.inverse(np.array([[40.0, 40.0], [-40.0, -40.0]]))
    np.testing.assert_allclose(out[0], y.max(0), rtol=1e-9)
    np.testing.assert_allclose(out[1], y.min(0), atol=1e-15)
    # the range travels with the transform (checkpoints), and old dicts without it load
    d = lt.to_dict()
    np.testing.assert_array_equal(LabelTransform.from_dict(d).inverse([[40.0, 40.0]]), out[:1])
    old = {k: v for k, v in d.items() if k not in ("lo", "hi")}
    assert LabelTransform.from_dict(old).inverse([[40.0, 40.0]])[0, 0] > 1e6


def test_label_transform_rejects_bad_labels():
    with pytest.raises(InputShapeError, match="eps_mean"):
        LabelTransform.fit(np.array([[0.01, 1e-6], [-0.5, 1e-6]]))


def test_feature_norm_wedge_misses_distinguishable():
    x = np.array([0.0, 0.001, 0.05, 0.3, -1.0, 10.0], dtype=np.float32).reshape(1, 1, 1, 6)
    out = FeatureNorm("wedge", scale=0.05, clip=10.0).apply(x)
    np.testing.assert_allclose(out.ravel(), [0.0, 0.02, 1.0, 6.0, -1.0, 10.0], rtol=1e-6)
    hits = out.ravel()[[0, 1, 2, 3, 5]]
    assert hits.min() >= 0.0 > out.ravel()[4]
    s = FeatureNorm("sdf", scale=0.05).apply(
        np.array([-0.01, 0.02], np.float32).reshape(1, 1, 1, 2)
    )
    np.testing.assert_allclose(s.ravel(), [-0.2, 0.4], rtol=1e-6)
    with pytest.raises(InputShapeError):
        FeatureNorm("sdf").apply(np.full((1, 1, 2, 2), np.nan, np.float32))


def test_orientation_channels_appended():
    t = make_synthetic_table(8, 3, wedge=False)
    t["sdf_orientation"] = np.full_like(t["sdf"], 0.5)
    x = load_features(t, np.arange(8), FeatureNorm("sdf", orientation=True))
    assert x.shape == (8, 6, 20, 20)
    assert np.all(x[:, 3:] == 0.5)


def test_take_h5py_matches_numpy(tmp_path):
    a = np.arange(200 * 3, dtype=np.float32).reshape(200, 3)
    with h5py.File(tmp_path / "t.h5", "w") as f:
        f["a"] = a
    idx_sets = [np.array([5, 3, 3, 199, 0]), np.array([10, 11, 12]), np.array([0, 150])]
    with h5py.File(tmp_path / "t.h5", "r") as f:
        for idx in idx_sets:
            np.testing.assert_array_equal(take(f["a"], idx), a[idx])
        view = TableView({"a": f["a"], "b": np.arange(200)}, np.array([7, 2, 9]))
        np.testing.assert_array_equal(view["a"][np.array([2, 0])], a[[9, 7]])
        assert len(view["b"]) == 3


def test_success_labels_fallback_and_missing_field():
    t = {"eps_mean": np.array([0.001, 0.003, 0.002])}
    np.testing.assert_array_equal(success_labels(t, np.arange(3)), [False, True, False])
    t["success"] = np.array([True, False, True])
    np.testing.assert_array_equal(success_labels(t, np.arange(3)), [True, False, True])
    with pytest.raises(DatasetError, match="sdf"):
        load_features({"eps_mean": np.zeros(3)}, np.arange(3), FeatureNorm("sdf"))


def test_large_inputs_go_to_a_memory_map(monkeypatch):
    from nearcontact.learn.datasets import FeatureNorm, load_features, make_synthetic_table

    table = make_synthetic_table(16, seed=0)
    norm = FeatureNorm(feature="sdf")
    small = load_features(table, np.arange(16), norm)
    monkeypatch.setenv("NEARCONTACT_MAX_INMEMORY_GB", "0")
    mapped = load_features(table, np.arange(16), norm)
    assert isinstance(mapped, np.memmap) and not isinstance(small, np.memmap)
    np.testing.assert_array_equal(np.asarray(mapped), small)
