"""The Table I target set of ``reproduce --physics``: the paper grasp set, shake-labelled
(issue 8 item 4 / gap 1); the physics-off target set is unchanged."""

from __future__ import annotations

import json

import pytest


def test_physics_off_target_set_is_the_old_one():
    """Without physics: the preset restricted to the Barrett, seed + 1,000,003, quick's
    2 nominal grasps per object, nothing else changed (same dict, same hash)."""
    from nearcontact.data.config import config_hash, load_config
    from nearcontact.reproduce import target_config

    cfg = load_config("quick")
    want = json.loads(json.dumps(cfg))
    want["hands"] = [h for h in want["hands"] if h["name"] == "barrett"]
    want["seed"] = cfg["seed"] + 1_000_003
    want["name"] = "quick-target-barrett"
    want["grasps"]["per_object"] = 2
    got = target_config(cfg)
    assert got == want and config_hash(got) == config_hash(want)
    assert "source" not in got["grasps"] and got["physics"] == {"enabled": False}


def test_physics_target_set_is_the_paper_set():
    from nearcontact.data.config import load_config, validate_config
    from nearcontact.grasp.paper_grasps import PAPER_OBJECTS
    from nearcontact.reproduce import PRESET_PHYSICS_TARGET, target_config

    quick = target_config(load_config("quick"), physics=True)
    objects, per = PRESET_PHYSICS_TARGET["quick"]
    assert [o["name"] for o in quick["objects"]] == list(objects)
    assert set(objects) <= set(PAPER_OBJECTS)
    assert quick["grasps"]["source"] == "paper_set" and quick["grasps"]["per_object"] == per
    assert quick["physics"]["enabled"] is True and quick["physics"]["duration"] == 15.0
    assert [h["name"] for h in quick["hands"]] == ["barrett"]
    # one exact sample per paper grasp: no pose, orientation or joint noise
    n = quick["noise"]
    assert (n["n_translations"], n["n_orientations"], n["n_joint"]) == (1, 1, 0)
    assert n["sigma_rpy"] == 0.0 and n["translation_sigma_fraction"] == 0.0
    assert validate_config(quick) == quick  # normalised
    paper = target_config(load_config("paper"), physics=True)
    assert [o["name"] for o in paper["objects"]] == list(PAPER_OBJECTS)
    assert paper["grasps"]["per_object"] == 84  # the whole set: 7 x 84 = 588 grasps
    assert target_config(load_config("tiny"), physics=True) is None  # PR2 only


@pytest.mark.slow
def test_quick_physics_target_generates_one_sample_per_grasp(tmp_path):
    """The quick target set cut to one object: each stored pre-grasp is a paper grasp."""
    import numpy as np

    from nearcontact.data.config import load_config
    from nearcontact.data.generate import generate_dataset
    from nearcontact.geometry.mesh import load_object
    from nearcontact.grasp.paper_grasps import paper_grasp_set, paper_subset
    from nearcontact.hands.loading import load_hand
    from nearcontact.reproduce import target_config

    cfg = target_config(load_config("quick"), physics=True)
    cfg["objects"] = [{"name": "cylinder-s"}]
    cfg["grasps"]["per_object"] = 6
    cfg["physics"]["duration"] = 1.0
    t = generate_dataset(cfg, tmp_path / "t", progress=False).hand("barrett")
    gs = paper_grasp_set(load_hand("barrett"), {"cylinder-s": load_object("cylinder-s")})
    want = gs.subset(paper_subset(len(gs), 6))
    np.testing.assert_allclose(t["T_object_hand"][:], want.T_object_hand, atol=1e-12)
    assert set(t["shake_reason"][:]) != {"initial_collision"}
