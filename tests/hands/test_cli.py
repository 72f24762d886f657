"""The ``nearcontact hand`` sub-commands, through nearcontact.cli.main."""

from __future__ import annotations

import numpy as np
import pytest

from nearcontact.cli import main, parse_args


def test_list(capsys):
    assert main(["hand", "list"]) == 0
    out = capsys.readouterr().out
    for name, grids in (("barrett", "7 grids"), ("pr2", "2 grids"), ("shadow", "15 grids")):
        line = next(ln for ln in out.splitlines() if ln.startswith(name))
        assert grids in line


def test_check_builtin_and_custom_grids(capsys, tmp_path):
    assert main(["hand", "check", "barrett"]) == 0
    out = capsys.readouterr().out
    assert "4 DOF" in out and "0.333333 * f1 + 0.698132" in out and "grids (7)" in out
    assert "span" in out
    spec = tmp_path / "g.yaml"
    spec.write_text(
        "grids:\n  - {name: pad, link: l_finger_pad, center: [0, 0, 0], "
        "x_axis: [0.01, 0, 0], y_axis: [0, 0, 0.01], resolution: [4, 4]}\n"
    )
    assert main(["hand", "check", "pr2", "--grids", str(spec)]) == 0
    out = capsys.readouterr().out
    assert "grids (1)" in out and "pad on 'l_finger_pad': 4x4" in out


def test_check_errors(capsys, tmp_path):
    assert main(["hand", "check", "nosuchhand"]) == 1
    assert "barrett, pr2, shadow" in capsys.readouterr().err
    spec = tmp_path / "g.toml"
    spec.write_text('[[grid]]\nname = "x"\nlink = "nolink"\ncenter = [0, 0, 0]\n'
                    "x_axis = [0.01, 0, 0]\ny_axis = [0, 0.01, 0]\n")  # fmt: skip
    assert main(["hand", "check", "pr2", "--grids", str(spec)]) == 1
    assert "link 'nolink' does not exist" in capsys.readouterr().err
    assert main(["hand", "check", str(tmp_path / "missing.urdf")]) == 1
    assert "does not exist" in capsys.readouterr().err


@pytest.mark.parametrize(
    "name, q", [("barrett", ["0.5", "0.4", "0.8", "1.2"]), ("pr2", None), ("shadow", None)]
)
def test_show_png(tmp_path, name, q):
    from PIL import Image

    out = tmp_path / f"{name}.png"
    argv = ["hand", "show", name, "--png", str(out)] + (["--q", *q] if q else [])
    assert main(argv) == 0
    img = np.asarray(Image.open(out).convert("L"))
    assert img.shape == (700, 700)
    assert img.std() > 5  # something was drawn


def test_show_bad_q(tmp_path, capsys):
    out = tmp_path / "x.png"
    assert main(["hand", "show", "barrett", "--q", "0.1", "--png", str(out)]) == 1
    assert "needs 4 values" in capsys.readouterr().err
    assert main(["hand", "show", "pr2", "--q", "0.5", "--strict", "--png", str(out)]) == 1
    assert "outside the DOF limits" in capsys.readouterr().err
    assert not out.exists()


def test_parse_args_sets_func():
    args = parse_args(["hand", "show", "pr2", "--png", "x.png", "--q", "0.01"])
    assert callable(args.func) and args.q == [0.01] and args.png == "x.png"
