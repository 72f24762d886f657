"""Built-in BarrettHand BH8-280 (written from published dimensions; no third-party meshes).

Kinematics (GraspIt!'s ``Barrett.xml`` coupling; BH8-280 specifications)
    4 DOF ``q = [spread, f1, f2, f3]``.

    * ``spread`` in ``[0, 180 deg]`` drives the spread joints of fingers 1 and 2, which
      rotate in opposite senses about axes parallel to the palm normal (``+z``) through
      ``(0, +0.025, 0)`` (finger 1) and ``(0, -0.025, 0)`` (finger 2). Finger 3 is fixed,
      opposite them. At ``spread = 0`` fingers 1 and 2 are side by side on the ``+x``
      side of the palm and finger 3 faces them from the ``-x`` side.
    * flexion DOF ``d`` in ``[0, 144 deg]`` per finger: proximal joint ``d + 5 deg``,
      distal joint ``d / 3 + 40 deg``. Closing (``+d``) swings the finger toward the palm
      centre. Flexion DOFs have breakaway; the spread DOF has closing velocity 0.

Dimensions (metres; the published 50 / 70 / 55 mm knuckle-to-knuckle lengths)
    * spread link: its proximal joint lies 0.050 from the spread axis, radially outward,
      0.010 above the palm surface (finger 3: 0.050 from the palm centre along ``-x``);
    * proximal link 0.070 (proximal to distal joint), cross-section 0.025 x 0.020;
    * distal link 0.055 (distal joint to fingertip), cross-section 0.023 x 0.018;
    * palm: a cylinder of diameter 0.090 and height 0.080 below the palm surface.

Hand frame
    Origin at the centre of the palm surface (the face the fingers rise from), ``+z`` the
    approach direction out of the palm; the root link ``palm`` *is* the hand frame.

Link frames (every finger link)
    Origin on the joint axis; ``+z`` along the link toward the fingertip, ``-x`` the inner
    (object-facing) side, ``y`` the joint axis direction (joint axis is ``-y``).

Open configuration: ``[0, 0, 0, 0]`` (spread 0, fingers open: proximal 5 deg, distal 40 deg).
The distal joint's zero is rotated by ``-40 deg`` (:data:`DISTAL_REST`): at the open
configuration the distal link is in line with the proximal link (straight fingers, 5 deg
inward), and closing bends it by ``d / 3`` relative to the proximal. GraspIt!'s joint
values (``d + 5 deg``, ``d / 3 + 40 deg``) are kept exactly.

Grids (``barrett_grids.toml``): 7, 20 x 20 -- the palm surface and the inner faces of
the proximal and distal links of the three fingers.
"""

from __future__ import annotations

import math

import numpy as np

from ..model import HandModel, Joint, Link
from ._util import box, cylinder_z, grid_spec_path, rotate, translate

SPREAD_AXIS_OFFSET = 0.025  #: lateral offset of the spread axes of fingers 1, 2 (m)
KNUCKLE_LENGTH = 0.050  #: spread axis -> proximal joint (m)
KNUCKLE_HEIGHT = 0.010  #: proximal joint height above the palm surface (m)
PROXIMAL_LENGTH = 0.070
DISTAL_LENGTH = 0.055
PALM_RADIUS = 0.045
PALM_HEIGHT = 0.080
FLEX_MAX = math.radians(144.0)
PROXIMAL_OFFSET = math.radians(5.0)
DISTAL_OFFSET = math.radians(40.0)
DISTAL_RATIO = 1.0 / 3.0
#: distal joint value at which the distal link is in line with the proximal link: the
#: 40 deg offset of GraspIt!'s coupling lives in the distal link's frame, so the open
#: hand has straight fingers (as the real BH8 opens) rather than tips bent 45 deg inward
DISTAL_REST = DISTAL_OFFSET


def build(grids=None) -> HandModel:
    """The BarrettHand model; ``grids`` overrides the shipped grid spec."""
    links = [Link("palm", cylinder_z(PALM_RADIUS, -PALM_HEIGHT, 0.0))]
    joints = []
    knuckle_mesh = box([-0.0125, -0.0125, 0.0], [KNUCKLE_LENGTH + 0.0125, 0.0125, 0.020])
    prox_mesh = box([-0.010, -0.0125, 0.0], [0.010, 0.0125, PROXIMAL_LENGTH])
    dist_mesh = box([-0.009, -0.0115, 0.0], [0.009, 0.0115, DISTAL_LENGTH])
    bases = {
        1: ("revolute", translate(0.0, SPREAD_AXIS_OFFSET, 0.0), [0.0, 0.0, 1.0]),
        2: ("revolute", translate(0.0, -SPREAD_AXIS_OFFSET, 0.0), [0.0, 0.0, -1.0]),
        3: ("fixed", rotate([0, 0, 1], math.pi), [0.0, 0.0, 1.0]),
    }
    for f in (1, 2, 3):
        kind, origin, axis = bases[f]
        joints.append(
            Joint(
                f"f{f}_spread" if kind == "revolute" else f"f{f}_base",
                kind,
                "palm",
                f"f{f}_knuckle",
                origin,
                axis,
                0.0,
                math.pi if kind == "revolute" else 0.0,
                dof=0 if kind == "revolute" else -1,
            )
        )
        joints.append(
            Joint(
                f"f{f}_proximal_joint",
                "revolute",
                f"f{f}_knuckle",
                f"f{f}_proximal",
                translate(KNUCKLE_LENGTH, 0.0, KNUCKLE_HEIGHT),
                [0.0, -1.0, 0.0],
                PROXIMAL_OFFSET,
                FLEX_MAX + PROXIMAL_OFFSET,
                dof=f,
                multiplier=1.0,
                offset=PROXIMAL_OFFSET,
            )
        )
        joints.append(
            Joint(
                f"f{f}_distal_joint",
                "revolute",
                f"f{f}_proximal",
                f"f{f}_distal",
                translate(0.0, 0.0, PROXIMAL_LENGTH) @ rotate([0.0, -1.0, 0.0], -DISTAL_REST),
                [0.0, -1.0, 0.0],
                DISTAL_OFFSET,
                DISTAL_RATIO * FLEX_MAX + DISTAL_OFFSET,
                dof=f,
                multiplier=DISTAL_RATIO,
                offset=DISTAL_OFFSET,
            )
        )
        links += [
            Link(f"f{f}_knuckle", knuckle_mesh.copy()),
            Link(f"f{f}_proximal", prox_mesh.copy()),
            Link(f"f{f}_distal", dist_mesh.copy()),
        ]
    return HandModel(
        "barrett",
        links,
        joints,
        dof_names=["spread", "f1", "f2", "f3"],
        dof_limits=np.array([[0.0, math.pi]] + [[0.0, FLEX_MAX]] * 3),
        dof_velocities=[0.0, 1.0, 1.0, 1.0],
        breakaway=[False, True, True, True],
        T_hand_root=np.eye(4),
        grids=grid_spec_path("barrett") if grids is None else grids,
        source="builtin",
        open_configuration=np.zeros(4),
    )
