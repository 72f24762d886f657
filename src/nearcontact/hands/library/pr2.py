"""Built-in PR2 parallel gripper (written from published dimensions; no third-party meshes).

Kinematics
    1 DOF ``q = [gap]``: the distance between the two finger pads' contact faces, in
    ``[0, 0.09]`` m (fully open about 0.09 m, the PR2 gripper's published maximum
    opening). Two prismatic finger joints move symmetrically, each by ``gap / 2``
    (coupling multiplier 0.5). The real gripper's fingers swing on a four-bar linkage that
    keeps the pads nearly parallel; this model keeps them exactly parallel and moves them
    straight along ``+-y``. Closing velocity ``-1`` (closing reduces the gap); no breakaway.

Dimensions (metres, approximate)
    palm 0.040 (x) x 0.120 (y) x 0.050 (z, below the palm face); fingers 0.095 long
    (z) x 0.020 (x) x 0.010 (y); pads 0.022 (x) x 0.030 (z) x 0.006 (y) centred 0.075
    out of the palm face.

Hand frame
    Origin at the centre of the palm face the fingers project from, ``+z`` the approach
    direction (along the fingers), ``y`` the closing direction (left finger at ``+y``).
    The root link ``palm`` is the hand frame.

Link frames
    ``l_finger`` / ``l_finger_pad``: ``-y`` faces the other finger; the right finger's
    frames are the left's turned by 180 deg about ``z``. A pad's contact face is its
    ``y = 0`` plane.

Open configuration: ``[0.09]`` (fully open).

Materials (GraspIt!'s PR2 body files, used by the ``auto`` contact model of the epsilon
label, :mod:`nearcontact.grasp.contact_model`)
    pads ``rubber`` with Young's modulus 1.5 MPa (elastic: soft-finger contacts, friction
    1.0 against wood); palm and finger bars ``plastic`` (point contacts, 0.4 against wood).

Grids (``pr2_grids.toml``): 2, 20 x 20, one on each pad's contact face; they face each
other.
"""

from __future__ import annotations

import math

import numpy as np

from ..model import HandModel, Joint, Link
from ._util import box, grid_spec_path, rotate, translate

MAX_GAP = 0.09
PAD_HEIGHT = 0.075  #: pad centre above the palm face (m)
#: Young's modulus of the rubber pads (Pa): GraspIt!'s PR2 fingertip body files
#: (``models/robots/pr2_gripper/iv/2010/finger_tip_l.xml``: ``<material>rubber``,
#: ``<youngs>1500000``), which make its pad contacts soft-finger contacts.
PAD_YOUNGS = 1.5e6
#: The links declare materials (``hands.loading.builtin_declares_contacts``).
DECLARES_CONTACT_MATERIALS = True


def build(grids=None) -> HandModel:
    """The PR2 gripper model; ``grids`` overrides the shipped grid spec."""
    finger = box([-0.010, 0.006, 0.0], [0.010, 0.016, 0.095])
    pad = box([-0.011, 0.0, -0.015], [0.011, 0.006, 0.015])
    links = [
        Link("palm", box([-0.020, -0.060, -0.050], [0.020, 0.060, 0.0]), material="plastic"),
        Link("l_finger", finger.copy(), material="plastic"),
        Link("l_finger_pad", pad.copy(), material="rubber", youngs=PAD_YOUNGS),
        Link("r_finger", finger.copy(), material="plastic"),
        Link("r_finger_pad", pad.copy(), material="rubber", youngs=PAD_YOUNGS),
    ]
    joints = []
    for side, origin in (("l", np.eye(4)), ("r", rotate([0, 0, 1], math.pi))):
        joints.append(
            Joint(
                f"{side}_finger_joint",
                "prismatic",
                "palm",
                f"{side}_finger",
                origin,
                [0.0, 1.0, 0.0],
                0.0,
                MAX_GAP / 2,
                dof=0,
                multiplier=0.5,
            )
        )
        joints.append(
            Joint(
                f"{side}_pad_joint",
                "fixed",
                f"{side}_finger",
                f"{side}_finger_pad",
                translate(0.0, 0.0, PAD_HEIGHT),
                [0.0, 0.0, 1.0],
            )
        )
    return HandModel(
        "pr2",
        links,
        joints,
        dof_names=["gap"],
        dof_limits=[[0.0, MAX_GAP]],
        dof_velocities=[-1.0],
        breakaway=[False],
        T_hand_root=np.eye(4),
        grids=grid_spec_path("pr2") if grids is None else grids,
        source="builtin",
        open_configuration=[MAX_GAP],
    )
