"""Small helpers shared by the built-in hand modules (meshes from trimesh.creation)."""

from __future__ import annotations

import numpy as np
import trimesh

from ...conventions import axis_angle_to_matrix, make_transform


def translate(x: float, y: float, z: float) -> np.ndarray:
    """``(4, 4)`` translation."""
    return make_transform(None, [x, y, z])


def rotate(axis, angle: float, translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    """``(4, 4)``: rotation about ``axis`` by ``angle`` radians, then ``translation``."""
    return make_transform(axis_angle_to_matrix(np.asarray(axis, float), angle), translation)


def box(lo, hi) -> trimesh.Trimesh:
    """Axis-aligned box spanning ``lo`` ``(3,)`` to ``hi`` ``(3,)`` (metres, link frame)."""
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=translate(*((lo + hi) / 2)))


def cylinder_z(radius: float, z0: float, z1: float, sections: int = 48) -> trimesh.Trimesh:
    """Cylinder about the z axis from ``z = z0`` to ``z = z1``."""
    return trimesh.creation.cylinder(
        radius=radius, height=z1 - z0, sections=sections, transform=translate(0, 0, (z0 + z1) / 2)
    )


def capsule_z(radius: float, z0: float, z1: float, count=(16, 16)) -> trimesh.Trimesh:
    """Capsule about the z axis whose cylindrical part spans ``z0..z1`` (caps beyond)."""
    m = trimesh.creation.capsule(height=z1 - z0, radius=radius, count=list(count))
    m.apply_translation([0.0, 0.0, (z0 + z1) / 2])
    return m


def grid_spec_path(hand: str):
    """Path of the grid spec shipped with built-in ``hand``."""
    from pathlib import Path

    return Path(__file__).with_name(f"{hand}_grids.toml")
