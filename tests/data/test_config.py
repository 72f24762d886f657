"""Dataset config: schema validation, presets, hashing; errors before any work."""

from __future__ import annotations

import pytest
import yaml

from nearcontact.data.config import config_hash, load_config, preset_names, validate_config
from nearcontact.errors import ConfigError

BASE = {"hands": ["pr2"], "objects": ["cube-s"]}


def test_presets_load_and_have_paper_counts():
    assert {"quick", "paper", "tiny"} <= set(preset_names())
    paper = load_config("paper")
    assert [h["name"] for h in paper["hands"]] == ["barrett", "pr2", "shadow"]
    assert len(paper["objects"]) == 15
    assert {o["name"].rsplit("-", 1)[0] for o in paper["objects"]} == {
        "cube",
        "cylinder",
        "cone",
        "sphere",
        "ellipsoid",
    }
    n = paper["noise"]
    assert n["n_translations"] * n["n_orientations"] == 1280 and n["n_joint"] == 150
    assert load_config("quick")["name"] == "quick"


def test_defaults_filled_and_shorthand_normalised():
    cfg = validate_config(BASE)
    assert cfg["hands"] == [
        {"name": "pr2", "path": None, "grids": None, "noise": {k: None for k in cfg["noise"]}}
    ]
    assert cfg["objects"][0]["name"] == "cube-s"
    assert cfg["label"]["mode"] == "per_family" and cfg["label"]["failure_value"] == 0.0
    assert cfg["physics"] == {"enabled": False}
    assert cfg["features"]["n_rays"] == 30


@pytest.mark.parametrize(
    "raw, message",
    [
        (
            {"hands": ["barret"], "objects": ["cube-s"]},
            "hands[0].name: unknown hand 'barret' (known: barrett, pr2, shadow)",
        ),
        (
            {"hands": ["pr2"], "objects": ["cube-s", "cube-xl"]},
            "objects[1].name: unknown object 'cube-xl'",
        ),
        ({**BASE, "featurs": {}}, "featurs: unknown field"),
        ({**BASE, "label": {"mode": "per_grasp"}}, "label.mode: 'per_grasp' is not one of"),
        ({**BASE, "label": {"mu": -0.1}}, "label.mu: must be >= 0.0"),
        ({**BASE, "noise": {"n_joint": 1.5}}, "noise.n_joint: expected an integer"),
        ({**BASE, "shard": {"grasps": 0}}, "shard.grasps: must be >= 1"),
        ({**BASE, "features": {"wedge_max_rang": 0.1}}, "features.wedge_max_rang: unknown field"),
        (
            {"hands": [{"name": "pr2", "colour": 1}], "objects": ["cube-s"]},
            "hands[0].colour: unknown field",
        ),
        ({"hands": ["pr2"]}, "objects: required field missing"),
        (
            {"hands": [{"path": "/nonexistent/hand.urdf"}], "objects": ["cube-s"]},
            "hands[0].path: hand model file not found",
        ),
        (
            {"hands": ["pr2"], "objects": [{"path": "missing.stl"}]},
            "objects[0].path: mesh file not found",
        ),
        ({**BASE, "physics": {"enabled": "yes"}}, "physics: expected a mapping"),
        (
            {"hands": ["pr2", "pr2"], "objects": ["cube-s"]},
            "hands[1].name: hand 'pr2' listed twice",
        ),
    ],
)
def test_bad_configs_name_the_field(raw, message):
    with pytest.raises(ConfigError) as exc:
        validate_config(raw)
    assert message in str(exc.value)


def test_all_problems_reported_together():
    with pytest.raises(ConfigError) as exc:
        validate_config({"hands": ["barret"], "objects": ["nope"], "sed": 1})
    text = str(exc.value)
    assert "hands[0].name" in text and "objects[0].name" in text and "sed: unknown field" in text


def test_yaml_file_relative_paths_and_seed_override(tmp_path):
    mesh = tmp_path / "mug.stl"
    mesh.write_bytes(b"solid x\nendsolid x\n")
    (tmp_path / "cfg.yaml").write_text(
        yaml.safe_dump(
            {"hands": ["pr2"], "objects": [{"path": "mug.stl", "scale": 0.001}], "seed": 3}
        )
    )
    cfg = load_config(tmp_path / "cfg.yaml")
    assert cfg["objects"][0] == {"name": "mug", "path": str(mesh.resolve()), "scale": 0.001}
    assert cfg["seed"] == 3
    assert load_config(tmp_path / "cfg.yaml", seed=9)["seed"] == 9


def test_unknown_preset_or_missing_file():
    with pytest.raises(ConfigError, match="not a preset"):
        load_config("quik")


def test_hash_is_stable_and_sensitive():
    a = validate_config(BASE)
    assert config_hash(a) == config_hash(validate_config(dict(BASE)))
    assert config_hash(a) != config_hash(validate_config({**BASE, "seed": 1}))
    assert config_hash(a) != config_hash(validate_config({**BASE, "label": {"mu": 0.5}}))


def test_generate_rejects_bad_config_before_any_work(tmp_path):
    from nearcontact.data.generate import generate_dataset

    out = tmp_path / "out"
    with pytest.raises(ConfigError, match="unknown hand 'barret'"):
        generate_dataset({"hands": ["barret"], "objects": ["cube-s"]}, out, progress=False)
    with pytest.raises(ConfigError, match="featurs"):
        generate_dataset({**BASE, "featurs": {}}, out, progress=False)
    assert not out.exists()


def test_cli_generate_rejects_bad_input_before_work(tmp_path, capsys):
    from nearcontact.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("hands: [barret]\nobjects: [cube-s]\n")
    out = tmp_path / "out"
    assert main(["generate", str(bad), "--out", str(out)]) == 1
    assert "hands[0].name: unknown hand 'barret'" in capsys.readouterr().err
    assert main(["generate", "--preset", "quik", "--out", str(out)]) == 1
    assert "unknown preset" in capsys.readouterr().err
    assert not out.exists()
