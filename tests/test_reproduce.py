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
