"""Orientation channels and relative grid locations (paper III-D).

Orientation channel
    The dot product of each grid point's outward normal ``n_hand`` with the object's
    outward surface normal ``n_obj``: for the signed distance feature ``n_obj`` is the
    normalised TSDF gradient at the grid point; for the wedge feature it is the face
    normal at the nearest hit of the wedge. Values lie in ``[-1, 1]``; ``-1`` means
    the link surface faces the object surface head on; ``0`` is stored where a wedge
    misses entirely.

Relative grid locations
    Each grid's centre (mean of its points) and mean outward normal, in the palm (hand)
    frame and in the object frame: ``(B, G, 3)`` arrays. Together with the orientation
    maps they carry information similar to force-closure metrics (the paper's
    suggestion).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..conventions import invert_transform
from ._common import broadcast_pose_q
from .signed_distance import signed_distance_feature
from .wedge import wedge_feature


def sdf_orientation(hand, sdf, T_object_hand, q=None) -> np.ndarray:
    """Orientation channel of the signed distance feature, ``(B, G, H, W)`` float32."""
    return signed_distance_feature(hand, sdf, T_object_hand, q, return_orientation=True)[1]


def wedge_orientation(
    hand, caster, T_object_hand, q=None, n_rays: int = 30, **kwargs
) -> np.ndarray:
    """Orientation channel of the wedge feature at each wedge's nearest hit, ``(B, G, H, W)``."""
    return wedge_feature(hand, caster, T_object_hand, q, n_rays, return_details=True, **kwargs)[
        1
    ].orientation


@dataclass
class GridLocations:
    """Grid centres and mean normals, ``(B, G, 3)`` each, metres / unit vectors."""

    center_hand: np.ndarray
    normal_hand: np.ndarray
    center_object: np.ndarray
    normal_object: np.ndarray

    def as_array(self) -> np.ndarray:
        """``(B, G, 12)``: hand-frame centre, normal, object-frame centre, normal."""
        return np.concatenate(
            [self.center_hand, self.normal_hand, self.center_object, self.normal_object], axis=-1
        )


def grid_locations(hand, T_object_hand, q=None) -> GridLocations:
    """Relative locations of the grids in the palm (hand) frame and the object frame."""
    T, q = broadcast_pose_q(hand, T_object_hand, q)
    p_obj, n_obj = hand.grid_points(T, q)  # (B, G, H, W, 3)
    valid = np.stack([np.asarray(g.valid, bool) for g in hand.grids])  # (G, H, W)
    w = valid[None, ..., None].astype(np.float64)
    cnt = np.maximum(w.sum(axis=(2, 3)), 1.0)
    c_obj = (p_obj * w).sum(axis=(2, 3)) / cnt
    m = (n_obj * w).sum(axis=(2, 3))
    n_mean = m / np.maximum(np.linalg.norm(m, axis=-1, keepdims=True), 1e-12)
    T_hand_object = invert_transform(T)
    c_hand = (
        np.einsum("bij,bgj->bgi", T_hand_object[:, :3, :3], c_obj) + T_hand_object[:, None, :3, 3]
    )
    n_hand = np.einsum("bij,bgj->bgi", T_hand_object[:, :3, :3], n_mean)
    return GridLocations(c_hand, n_hand, c_obj, n_mean)
