"""Cross-validation results, Tables I / II layout, augmentation, plots."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from nearcontact.errors import ConfigError  # noqa: E402
from nearcontact.learn.datasets import make_synthetic_table  # noqa: E402
from nearcontact.learn.evaluate import (  # noqa: E402
    PAPER_TABLE1,
    PAPER_TABLE2,
    TABLE1_CLASS,
    augment_table,
    cross_validate,
    plot_class_accuracy,
    plot_pred_vs_true,
    plot_training_curves,
    table1,
    table2,
)

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def cv_results(small_table, tiny_config):
    cfg = tiny_config(epochs=2)
    out = {
        "sdf": cross_validate(small_table, "sdf", "regression", 3, "object", cfg, progress=False),
        "wedge": cross_validate(
            small_table, "wedge", "regression", 3, "object", cfg, progress=False
        ),
        "constant": cross_validate(
            small_table, "sdf", "regression", 3, "object", cfg, model="constant"
        ),
        "mlp": cross_validate(
            small_table, "sdf", "regression", 3, "object", cfg, model="mlp", progress=False
        ),
    }
    out["gq2_sdf"] = cross_validate(
        small_table, "sdf", "classification", 3, "object", cfg, progress=False
    )
    return out


def test_cv_out_of_fold_and_metrics(cv_results, small_table):
    r = cv_results["sdf"]
    assert set(np.unique(r.fold)) == {0, 1, 2}
    for f in range(3):  # object split: each object in one test fold only
        assert not set(r.object[r.fold == f]) & set(r.object[r.fold != f])
    assert np.all(np.isfinite(r.pred["eps_mean"])) and np.all(r.pred["eps_var"] >= 0)
    mae = np.mean(np.abs(r.pred["eps_mean"] - small_table["eps_mean"]))
    assert r.metrics["mae_mu"] == pytest.approx(mae)
    assert r.metrics["mean_eps"] == pytest.approx(small_table["eps"].mean())
    assert len(r.histories) == 3


def test_constant_baseline_is_train_fold_mean(cv_results, small_table):
    r = cv_results["constant"]
    for f in range(3):
        expect = small_table["eps_mean"][r.fold != f].mean()
        np.testing.assert_allclose(r.pred["eps_mean"][r.fold == f], expect)


def test_table2_layout(cv_results):
    by = {k: cv_results[k] for k in ("sdf", "wedge", "constant", "mlp")}
    md, data = table2({"barrett": by, "myhand": {"sdf": by["sdf"]}})
    lines = [x for x in md.splitlines() if x.startswith("|")]
    assert lines[0].count("|") == 12  # 11 columns
    assert len(lines) == 2 + 4 + 1
    assert "| barrett | SDF CNN |" in md and "| barrett | joint+pose MLP |" in md
    d = data["barrett"]
    assert d["paper_mean_eps"] == 0.0239
    assert d["sdf"]["paper_mae_mu"] == PAPER_TABLE2["barrett"]["sdf"][0] == 1.45e-3
    assert d["wedge"]["paper_ratio"] == pytest.approx(3.29e-3 / 0.0239)
    assert d["constant"]["vs_constant"] == pytest.approx(1.0)
    assert d["sdf"]["mae_mu"] == cv_results["sdf"].metrics["mae_mu"]
    assert data["myhand"]["sdf"]["paper_mae_mu"] is None
    with pytest.raises(ConfigError):
        table2({"x": {"sdf": cv_results["gq2_sdf"]}})


def test_table1_layout_and_eps_baseline(cv_results, small_table):
    res = {
        "sdf": {"gq1": cv_results["sdf"], "gq2": cv_results["gq2_sdf"]},
        "wedge": {"gq1": cv_results["wedge"]},
    }
    md, data = table1(res)
    rows = data["rows"]
    row_of = np.array([TABLE1_CLASS.get(str(c), str(c)) for c in small_table["object_class"]])
    classes = sorted(set(row_of))
    assert set(rows) == {*classes, "all"}
    success = small_table["eps_mean"] > 0.002
    assert rows["all"]["successes"] == success.sum()
    assert sum(rows[c]["successes"] + rows[c]["failures"] for c in classes) == len(success)
    for c in classes:  # brute-force accuracy of the eps > 0.002 baseline
        sel = row_of == c
        assert rows[c]["eps"] == pytest.approx(
            np.mean((small_table["eps"][sel] > 0.002) == success[sel])
        )
    gq1 = np.mean((cv_results["sdf"].pred["eps_mean"] > 0.002) == success)
    assert rows["all"]["gq1"]["sdf"] == pytest.approx(gq1)
    assert rows["cube"]["paper"] == PAPER_TABLE1["cube"]
    assert sum(p["successes"] for p in PAPER_TABLE1.values()) == 210
    assert sum(p["successes"] + p["failures"] for p in PAPER_TABLE1.values()) == 572
    lines = [x for x in md.splitlines() if x.startswith("|")]
    assert lines[0].count("|") == 9 and len(lines) == 2 + len(classes) + 1
    assert "(80%/84%)" in md  # paper GQ Model 4 for cubes
    assert "n/a" in md  # GQ3/GQ4 not run


def _feature_fn_factory(calls):
    def feature_fn(hand, obj, T, q):
        calls.append((hand, obj, len(T)))
        # an analytic "feature": every SDF cell holds the hand's x translation
        return {
            "sdf": np.broadcast_to(T[:, 0, 3, None, None, None], (len(T), 2, 20, 20)).astype(
                np.float32
            )
        }

    return feature_fn


def test_augment_table_recomputes_features():
    t = make_synthetic_table(40, 2, n_objects=2, wedge=False)
    calls = []
    aug = augment_table(
        t, 50, _feature_fn_factory(calls), np.random.default_rng(0), indices=np.arange(10)
    )
    assert len(aug["sdf"]) == 500 and aug["augmented"].all()
    assert sorted(c[:2] for c in calls) == [("synthetic", "obj-0"), ("synthetic", "obj-1")]
    np.testing.assert_array_equal(
        aug["sdf"][:, 0, 0, 0], aug["T_object_hand"][:, 0, 3].astype(np.float32)
    )
    src = aug["source_index"]
    np.testing.assert_array_equal(aug["eps_mean"], t["eps_mean"][src])
    # the pose noise, expressed in the hand frame, has the requested spread
    T0 = t["T_object_hand"][src]
    dT = np.linalg.inv(T0) @ aug["T_object_hand"]
    assert np.std(dT[:, :3, 3]) == pytest.approx(0.005, rel=0.1)
    ang = np.arccos(np.clip((np.trace(dT[:, :3, :3], axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert np.sqrt(np.mean(ang**2)) == pytest.approx(0.05 * np.sqrt(3), rel=0.15)


def test_cv_with_augmentation_trains_on_train_folds_only(small_table, tiny_config):
    seen = []

    def augment(table, train_idx):
        seen.append(np.asarray(train_idx))
        return augment_table(
            table, 2, _feature_fn_factory([]), np.random.default_rng(1), indices=train_idx
        )

    r = cross_validate(small_table, "sdf", "classification", 3, "object", tiny_config(epochs=1),
                       augment=augment, progress=False)  # fmt: skip
    assert len(seen) == 3
    for f, tr in enumerate(seen):
        assert not set(tr) & set(np.flatnonzero(r.fold == f))


def test_plots_written(cv_results, tmp_path):
    p1 = plot_pred_vs_true({"sdf": cv_results["sdf"]}, tmp_path / "a.png")
    _, d1 = table1({"sdf": {"gq1": cv_results["sdf"], "gq2": cv_results["gq2_sdf"]}})
    p2 = plot_class_accuracy(d1, tmp_path / "b.png")
    p3 = plot_training_curves({"sdf": cv_results["sdf"].histories}, tmp_path / "c.png")
    for p in (p1, p2, p3):
        assert p.read_bytes()[:8] == PNG


def test_table1_folds_boxes_into_cubes_and_spheres_into_ellipsoids(cv_results):
    """Table I has no box or sphere row: their grasps count as cubes and ellipsoids."""
    import dataclasses

    r = cv_results["sdf"]
    n = len(r.fold)
    cls = np.array(["box", "cube", "sphere", "ellipsoid", "cone"] * (n // 5 + 1))[:n]
    folded = dataclasses.replace(r, object_class=cls)
    _, data = table1({"sdf": {"gq1": folded}})
    rows = data["rows"]
    assert set(rows) == {"cube", "ellipsoid", "cone", "all"}
    success = np.asarray(r.truth["success"], bool)
    sel = np.isin(cls, ["box", "cube"])
    assert rows["cube"]["successes"] + rows["cube"]["failures"] == sel.sum()
    assert rows["cube"]["successes"] == success[sel].sum()
    assert rows["cube"]["paper"] == PAPER_TABLE1["cube"]
