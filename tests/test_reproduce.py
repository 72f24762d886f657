"""The main job end to end on the tiny preset: generate -> train -> evaluate -> report."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("torch")


def test_reproduce_tiny_end_to_end(tmp_path, capsys):
    from nearcontact.cli import main

    out = tmp_path / "report"
    assert (
        main(["reproduce", "--preset", "tiny", "--out", str(out), "--no-progress", "--epochs", "2"])
        == 0
    )
    printed = capsys.readouterr().out
    assert "Table II analogue" in printed and "pr2" in printed
    report = (out / "report.md").read_text()
    assert "preset `tiny`" in report and "MAE mu_eps" in report
    summary = json.loads((out / "summary.json").read_text())
    row = summary["table2"]["pr2"]
    for model in ("sdf", "wedge", "constant", "mlp"):
        assert row[model]["mae_mu"] is not None and row[model]["mae_mu"] >= 0
    assert summary["epochs"] == 2
    # the dataset is a complete, verified dataset directory; a rerun resumes it
    from nearcontact.data.store import open_dataset

    ds = open_dataset(out / "dataset")
    assert len(ds) > 0 and ds.hands == ["pr2"]
    assert (
        main(
            [
                "reproduce",
                "--preset",
                "tiny",
                "--out",
                str(out),
                "--no-progress",
                "--epochs",
                "1",
                "--no-table1",
            ]
        )
        == 0
    )


def test_target_config_physics_switch():
    """``--physics`` turns the shake-test label on for the Table I target set only."""
    from nearcontact.data.config import load_config
    from nearcontact.reproduce import target_config

    cfg = load_config("quick")
    assert any(h["name"] == "barrett" for h in cfg["hands"])
    plain = target_config(cfg)
    assert plain["physics"] == {"enabled": False} and cfg["physics"] == {"enabled": False}
    phys = target_config(cfg, physics=True)
    assert phys["physics"]["enabled"] is True and phys["physics"]["duration"] == 15.0
    assert [h["name"] for h in phys["hands"]] == ["barrett"]
    assert phys["seed"] == plain["seed"] != cfg["seed"]
    # only the label switch differs from the default target set
    assert {k: v for k, v in phys.items() if k != "physics"} == {
        k: v for k, v in plain.items() if k != "physics"
    }
    assert target_config(load_config("tiny"), physics=True) is None  # PR2 only
