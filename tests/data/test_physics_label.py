"""The optional physics label of dataset generation (issue 8 item 6): ``physics: {enabled:
true}`` runs the MuJoCo shake test per sample and stores ``success`` / ``shake_reason``."""

from __future__ import annotations

import copy
import hashlib

import numpy as np
import pytest

pytest.importorskip("mujoco")

from nearcontact.errors import ConfigError  # noqa: E402

#: every outcome ``ShakeResult.reason`` can take
REASONS = {
    "held",
    "initial_collision",
    "no_contact",
    "not_lifted",
    "dropped",
    "slipped",
    "unstable",
}
PHYSICS = {"enabled": True, "duration": 0.5, "lift": 0.05}


def small(physics=None) -> dict:
    """The tiny preset cut to 2 shards x 1 grasp x 2 variations (4 samples)."""
    from nearcontact.data.config import load_config

    raw = copy.deepcopy(load_config("tiny"))
    raw["grasps"] = {**raw["grasps"], "per_object": 1}
    raw["noise"] = {**raw["noise"], "n_translations": 1, "n_orientations": 2}
    raw["physics"] = physics if physics is not None else {"enabled": False}
    return raw


def shard_hashes(root) -> dict:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted((root / "shards").glob("*.h5"))
    }


@pytest.fixture(scope="module")
def physics_ds(tmp_path_factory):
    from nearcontact.data.generate import generate_dataset

    root = tmp_path_factory.mktemp("phys") / "serial"
    return generate_dataset(small(dict(PHYSICS)), root, progress=False)


def test_config_physics_block_validated_and_defaults():
    from nearcontact.data.config import PHYSICS_SCHEMA, load_config

    cfg = load_config(small({"enabled": True, "duration": 2.0}))
    assert cfg["physics"]["duration"] == 2.0
    for key, spec in PHYSICS_SCHEMA["fields"].items():
        if key not in ("duration", "enabled"):
            assert cfg["physics"][key] == spec["default"], key
    # disabled: normalised to the old default whatever else it holds (same hash)
    assert load_config(small({"enabled": False, "duration": 2.0}))["physics"] == {"enabled": False}
    for bad, msg in (
        ({"enabled": True, "duration": -1.0}, "physics.duration: must be >= 0"),
        ({"enabled": True, "timestep": 0.0}, "physics.timestep: must be > 0"),
        ({"enabled": True, "shake_axis": "w"}, "physics.shake_axis: 'w' is not one of"),
        ({"enabled": True, "durtion": 1.0}, "physics.durtion: unknown field"),
        ({"enabled": True, "density": "heavy"}, "physics.density: expected a number"),
    ):
        with pytest.raises(ConfigError, match=msg.replace("(", r"\(")):
            load_config(small(bad))


def test_success_and_reason_fields(physics_ds):
    t = physics_ds.hand("pr2")
    n = len(t)
    assert n == 4
    success = t["success"][:]
    reason = t["shake_reason"][:]
    assert success.dtype == np.bool_ and success.shape == (n,)
    assert reason.shape == (n,) and set(reason) <= REASONS
    np.testing.assert_array_equal(success, reason == "held")


def test_label_is_the_shake_test_of_the_stored_pregrasp(physics_ds):
    """A stored sample re-simulated directly with shake_test gives the stored outcome."""
    from nearcontact.data.generate import _load_hand
    from nearcontact.geometry.mesh import load_object
    from nearcontact.grasp.physics import shake_test

    t = physics_ds.hand("pr2")
    cfg = physics_ds.attrs["config"]
    hand = _load_hand(cfg["hands"][0])
    for i in (0, len(t) - 1):
        r = shake_test(
            hand,
            load_object(str(t["object"][i])),
            t["T_object_hand"][i],
            t["q0"][i],
            duration=0.5,
            lift=0.05,
            mu=cfg["label"]["mu"],
            record_hz=0,
        )
        assert r.reason == t["shake_reason"][i]
        assert r.success == bool(t["success"][i])


def test_other_columns_unchanged_and_process_identical(physics_ds, tmp_path):
    from nearcontact.data.generate import generate_dataset

    off = generate_dataset(small(), tmp_path / "off", progress=False).hand("pr2")
    on = physics_ds.hand("pr2")
    assert "success" not in off and "shake_reason" not in off
    for name in ("eps", "eps_mean", "T_object_hand", "q0", "q", "sdf", "wedge", "group"):
        np.testing.assert_array_equal(off[name][:], on[name][:], err_msg=name)
    proc = generate_dataset(
        small(dict(PHYSICS)), tmp_path / "proc", executor="process", workers=2, progress=False
    )
    assert shard_hashes(proc.root) == shard_hashes(physics_ds.root)
    # resume of a complete physics dataset keeps every shard
    again = generate_dataset(small(dict(PHYSICS)), tmp_path / "proc", progress=False)
    assert shard_hashes(again.root) == shard_hashes(physics_ds.root)
