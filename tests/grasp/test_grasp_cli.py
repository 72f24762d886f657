"""``nearcontact grasp``."""

from __future__ import annotations

from nearcontact.cli import main


def test_grasp_default(capsys):
    assert main(["grasp", "--hand", "barrett", "--object", "sphere-s"]) == 0
    out = capsys.readouterr().out
    assert "nominal grasp" in out and "epsilon =" in out and "contact(s)" in out


def test_grasp_pose_png_noise(tmp_path, capsys):
    png = tmp_path / "g.png"
    argv = ["grasp", "--hand", "barrett", "--object", "sphere-s",
            "--pose", "0", "0", "-0.05", "0", "0", "0", "--png", str(png),
            "--noise", "--n-noise", "4"]  # fmt: skip
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "ok: force closure" in out
    assert "expected epsilon over" in out
    assert png.exists() and png.stat().st_size > 1000


def test_grasp_bad_q(capsys):
    assert main(["grasp", "--hand", "pr2", "--object", "cube-s", "--q", "0.1", "0.2"]) == 1
    assert "--q needs 1 values" in capsys.readouterr().err
