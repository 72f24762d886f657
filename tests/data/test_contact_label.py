"""``label.contact``: config normalisation (hashes of earlier configs hold) and the labels."""

from __future__ import annotations

import numpy as np
import pytest

from nearcontact.data.config import config_hash, load_config, validate_config
from nearcontact.errors import ConfigError

from ._util import shard_hashes, tiny


def _cfg(hands, **label):
    return validate_config({"hands": hands, "objects": ["cube-s"], "label": label})


def test_contact_normalised_away_where_labels_are_unchanged():
    barrett = _cfg(["barrett", "shadow"])
    assert "contact" not in barrett["label"]  # auto == hard: no hand declares materials
    for c in ("hard", "auto"):
        assert config_hash(_cfg(["barrett", "shadow"], contact=c)) == config_hash(barrett)
    assert _cfg(["barrett"], contact="soft")["label"]["contact"] == "soft"
    assert "contact" not in _cfg(["pr2"])["label"]  # default hard: the label of before
    pr2 = _cfg(["pr2"], contact="auto")
    assert pr2["label"]["contact"] == "auto"  # the PR2 declares rubber pads
    assert config_hash(_cfg(["pr2"], contact="hard")) == config_hash(_cfg(["pr2"]))
    assert config_hash(pr2) != config_hash(_cfg(["pr2"]))
    paper = load_config("paper")  # the paper preset scores GraspIt!'s contact types
    assert paper["label"]["contact"] == "auto"
    with pytest.raises(ConfigError, match="label.contact"):
        _cfg(["pr2"], contact="elastic")


@pytest.mark.slow
def test_generated_labels_per_contact_model(tmp_path):
    from nearcontact.data.generate import generate_dataset
    from nearcontact.data.store import open_dataset

    small = dict(noise={"n_translations": 2, "n_orientations": 2, "n_joint": 0})
    runs = {}
    for hands in (["barrett"], ["pr2"]):
        for c in ("hard", "auto"):
            root = tmp_path / f"{hands[0]}_{c}"
            cfg = tiny(hands=hands, objects=["cylinder-s"], label={"contact": c}, **small)
            runs[hands[0], c] = generate_dataset(cfg, root, progress=False)
    # Barrett: auto is hard, shard files bit-identical
    assert shard_hashes(runs["barrett", "auto"].root) == shard_hashes(runs["barrett", "hard"].root)
    a = open_dataset(runs["pr2", "auto"].root).hand("pr2")
    h = open_dataset(runs["pr2", "hard"].root).hand("pr2")
    for k in ("sdf", "wedge", "T_object_hand", "q0", "q", "q_final"):
        np.testing.assert_array_equal(a[k][:], h[k][:])  # same variations, closings, features
    assert not np.array_equal(a["eps"][:], h["eps"][:])
    assert a["eps"][:].mean() > h["eps"][:].mean()


def test_hand_fingerprint_reads_materials_only_for_auto():
    import nearcontact as nc
    from nearcontact.data.provenance import hand_fingerprint

    pr2, barrett = nc.load_hand("pr2"), nc.load_hand("barrett")
    assert hand_fingerprint(pr2, materials=True) != hand_fingerprint(pr2)
    assert hand_fingerprint(barrett, materials=True) == hand_fingerprint(barrett)
