"""A one-pad test hand with analytic geometry, for the feature tests.

A base link ``palm`` (no grid) and a square pad link ``pad`` (4 x 4 x 1 cm box centred
on its link frame) on a prismatic joint along the hand's +z (0 .. 5 cm). One grid of
``res x res`` points on the pad's +z face (z = 5 mm in the pad frame), normal +z.
"""

from __future__ import annotations

import numpy as np
import trimesh

from nearcontact.hands.model import HandModel, Joint, Link

PAD_HALF_THICKNESS = 0.005


def paddle_hand(res: int = 8, width: float = 0.04) -> HandModel:
    palm = trimesh.creation.box(extents=(0.1, 0.1, 0.01))
    palm.apply_translation([0, 0, -0.02])
    pad = trimesh.creation.box(extents=(width, width, 2 * PAD_HALF_THICKNESS))
    joint = Joint(
        name="slide",
        type="prismatic",
        parent="palm",
        child="pad",
        origin=np.eye(4),
        axis=np.array([0.0, 0.0, 1.0]),
        lower=0.0,
        upper=0.05,
        dof=0,
    )
    grids = [
        {
            "name": "pad",
            "link": "pad",
            "center": [0.0, 0.0, PAD_HALF_THICKNESS],
            "x_axis": [width * 0.9, 0.0, 0.0],
            "y_axis": [0.0, width * 0.9, 0.0],
            "resolution": [res, res],
        }
    ]
    return HandModel(
        "paddle",
        [Link("palm", palm, None), Link("pad", pad, "slide")],
        [joint],
        ["slide"],
        [[0.0, 0.05]],
        grids=grids,
        source="test",
    )
