"""Geometric primitives of robot description formats, as triangle meshes.

URDF and MJCF describe collision geometry partly with primitives (boxes, cylinders,
spheres, capsules, ellipsoids). Everything downstream of the loaders (grids, ray
casting, distance queries) works on :class:`trimesh.Trimesh`, so the loaders turn each
primitive into a closed, outward-oriented mesh with these functions.

Every primitive is centred at the origin of its own frame, in metres; cylinders and
capsules are aligned with ``+z`` (the convention of both URDF and MJCF). The arguments
follow the *full* sizes of URDF (``box size`` = edge lengths, ``cylinder length`` =
height); the MJCF loader converts MJCF's half-sizes before calling them.

A bad size (non-finite, zero or negative) raises :class:`~nearcontact.errors.HandModelError`
naming the primitive and the offending dimension; the loaders catch it and report it
together with the other problems of the model, naming the link.
"""

from __future__ import annotations

import numpy as np
import trimesh

from ..errors import HandModelError

#: Number of segments around the circumference of cylinders and capsules.
CIRCLE_SECTIONS: int = 32
#: Icosphere subdivision level for spheres and ellipsoids (642 vertices).
SPHERE_SUBDIVISIONS: int = 3

__all__ = [
    "box_mesh",
    "cylinder_mesh",
    "capsule_mesh",
    "sphere_mesh",
    "ellipsoid_mesh",
    "scale_mesh",
    "transformed",
]


def _positive(value, what: str, primitive: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise HandModelError(f"{primitive}: {what} must be finite and > 0, got {arr.tolist()}")
    return arr


def box_mesh(size) -> trimesh.Trimesh:
    """Box with edge lengths ``size`` ``(3,)`` metres, centred at the origin, axis aligned.

    12 triangles, 8 vertices, watertight.
    """
    size = _positive(size, "size", "box")
    if size.shape != (3,):
        raise HandModelError(f"box: size must have 3 entries, got {size.tolist()}")
    return trimesh.creation.box(extents=size)


def cylinder_mesh(radius: float, length: float, sections: int = CIRCLE_SECTIONS) -> trimesh.Trimesh:
    """Cylinder of ``radius`` and total ``length`` (metres) along ``+z``, centred at the origin.

    The round side is a ``sections``-gon whose vertices lie on the circle (the
    polygon is inscribed, so the mesh is slightly inside the true cylinder).
    """
    r = float(_positive(radius, "radius", "cylinder"))
    h = float(_positive(length, "length", "cylinder"))
    return trimesh.creation.cylinder(radius=r, height=h, sections=int(sections))


def capsule_mesh(radius: float, length: float, sections: int = CIRCLE_SECTIONS) -> trimesh.Trimesh:
    """Capsule along ``+z``: a cylinder of ``radius`` and ``length`` (the distance between
    the two hemisphere centres, metres) capped by two hemispheres; centred at the origin.

    The total extent along z is ``length + 2 * radius``. ``length`` may be 0 (a sphere).
    """
    r = float(_positive(radius, "radius", "capsule"))
    h = float(np.asarray(length, dtype=np.float64))
    if not np.isfinite(h) or h < 0.0:
        raise HandModelError(f"capsule: length must be finite and >= 0, got {h}")
    if h == 0.0:
        return sphere_mesh(r)
    return trimesh.creation.capsule(height=h, radius=r, count=[int(sections), int(sections)])


def sphere_mesh(radius: float, subdivisions: int = SPHERE_SUBDIVISIONS) -> trimesh.Trimesh:
    """Icosphere of ``radius`` metres centred at the origin (vertices on the sphere)."""
    r = float(_positive(radius, "radius", "sphere"))
    return trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=r)


def ellipsoid_mesh(radii, subdivisions: int = SPHERE_SUBDIVISIONS) -> trimesh.Trimesh:
    """Axis-aligned ellipsoid with semi-axes ``radii`` ``(3,)`` metres, centred at the origin."""
    radii = _positive(radii, "radii", "ellipsoid")
    if radii.shape != (3,):
        raise HandModelError(f"ellipsoid: radii must have 3 entries, got {radii.tolist()}")
    mesh = trimesh.creation.icosphere(subdivisions=int(subdivisions), radius=1.0)
    return scale_mesh(mesh, radii)


def scale_mesh(mesh: trimesh.Trimesh, scale) -> trimesh.Trimesh:
    """Return a copy of ``mesh`` with vertices multiplied by ``scale``.

    ``scale`` is a scalar or ``(3,)`` per-axis factor (URDF ``<mesh scale="sx sy sz">``,
    MJCF ``<mesh scale>``). Factors must be finite and non-zero; an odd number of
    negative factors mirrors the mesh, and the face winding is flipped so that the
    normals still point outward.
    """
    s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)).copy()
    if not np.all(np.isfinite(s)) or np.any(s == 0.0):
        raise HandModelError(f"mesh scale must be finite and non-zero, got {s.tolist()}")
    out = mesh.copy()
    if np.all(s == 1.0):
        return out
    out.vertices = np.asarray(mesh.vertices, dtype=np.float64) * s
    if np.prod(np.sign(s)) < 0:
        out.invert()
    return out


def transformed(mesh: trimesh.Trimesh, T) -> trimesh.Trimesh:
    """Return a copy of ``mesh`` with the rigid transform ``T`` ``(4, 4)`` applied to it."""
    out = mesh.copy()
    T = np.asarray(T, dtype=np.float64)
    if not np.allclose(T, np.eye(4), atol=0.0, rtol=0.0):
        out.apply_transform(T)
    return out
