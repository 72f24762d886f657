"""ShakeConfig.support: the table, or a free-floating object that gets its weight at the lift."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

import nearcontact  # noqa: E402
from nearcontact.conventions import make_transform  # noqa: E402
from nearcontact.errors import ConfigurationError  # noqa: E402
from nearcontact.sim import ShakeConfig, ShakeTrial, build_scene, shake_test  # noqa: E402

PAD = 0.075  # PR2 pads out of the palm


def pr2_from_below():
    """The side grasp of ``test_trial.py`` turned to point up at the box from under it
    (pads across the 6 cm width, 2.5 cm over the 9 cm box's bottom face): the fingers
    start below the table top of the ``"table"`` support."""
    R = np.stack([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]], axis=1)
    side = make_transform(R, [PAD, 0.0, 0.0])
    down = make_transform(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]))
    T = down @ side
    T[2, 3] -= 0.025
    return T


@pytest.fixture(scope="module")
def setup():
    hand = nearcontact.load_hand("pr2")
    box = nearcontact.load_object("box-m")
    cfg = ShakeConfig(duration=0.6, lift_time=0.4, hold_time=0.1, record_hz=0.0, grip_force=15.0)
    return hand, box, cfg


def test_support_is_checked():
    with pytest.raises(ConfigurationError, match="support"):
        ShakeConfig(support="floor")


def test_a_grasp_from_below_collides_with_the_table_and_holds_free(setup):
    hand, box, cfg = setup
    on_table = shake_test(hand, box, pr2_from_below(), config=cfg)
    assert on_table.reason == "initial_collision"
    free = shake_test(hand, box, pr2_from_below(), config=cfg, support="free")
    assert free.reason == "held" and free.lifted and free.initial_penetration == 0.0


def test_free_object_floats_until_the_lift_then_has_its_weight(setup):
    hand, box, cfg = setup
    cfg = cfg.replace(support="free")
    scene = build_scene(hand, box, pr2_from_below(), config=cfg)
    assert scene.table_geom == -1 and scene.support == "free"
    trial = ShakeTrial(scene, cfg)
    z0 = float(trial.data.xipos[scene.object_body][2])
    assert trial.pre_grasp() is None and trial.settle() is None
    assert abs(float(trial.data.xipos[scene.object_body][2]) - z0) < 1e-4  # weightless
    assert trial.close() is None and scene.model.body_gravcomp[scene.object_body] == 1.0
    assert trial.lift() is None and scene.model.body_gravcomp[scene.object_body] == 0.0
    # the weight is real: a grip too weak for it lets the box fall out of the hand
    weak = shake_test(hand, box, pr2_from_below(), config=cfg, grip_force=0.02)
    assert not weak.success and weak.reason in ("not_lifted", "dropped", "slipped")
    # a reused scene starts weightless again
    again = shake_test(hand, box, pr2_from_below(), config=cfg, scene=scene)
    assert again.reason == "held"
