"""The paper's fundamental shapes, each in three sizes (``-s``, ``-m``, ``-l``).

Shapes are built deterministically with :mod:`trimesh.creation`, are watertight,
in metres, and centred on their volume centre of mass (cylinder and cone axes
along the object's ``z``). They are addressable by name (``"cube-m"``) everywhere
a mesh path is accepted (:func:`nearcontact.load_object`).

=========  ============================  =====================  ======================  =====================
shape      parameters (metres)           ``-s``                 ``-m``                  ``-l``
=========  ============================  =====================  ======================  =====================
cube       side                          0.040                  0.060                   0.090
box        sides x, y, z                 0.030, 0.045, 0.060    0.040, 0.060, 0.090     0.060, 0.090, 0.130
cylinder   radius, height                0.020, 0.060           0.030, 0.090            0.040, 0.130
cone       base radius, height           0.025, 0.060           0.035, 0.090            0.050, 0.130
sphere     radius                        0.025                  0.035                   0.050
ellipsoid  semi-axes a, b, c             0.020, 0.025, 0.035    0.030, 0.035, 0.050     0.040, 0.050, 0.070
=========  ============================  =====================  ======================  =====================

Tessellation: spheres are icospheres with 5,120 faces (4 subdivisions), ellipsoids
scaled icospheres with 1,280 faces, cylinders and cones 64 segments around.
"""

from __future__ import annotations

import numpy as np
import trimesh

from ..errors import InvalidMeshError

SIZES = ("s", "m", "l")

#: shape -> size -> parameters (metres); see the module docstring.
SHAPE_PARAMETERS: dict[str, dict[str, tuple[float, ...]]] = {
    "cube": {"s": (0.040,), "m": (0.060,), "l": (0.090,)},
    "box": {"s": (0.030, 0.045, 0.060), "m": (0.040, 0.060, 0.090), "l": (0.060, 0.090, 0.130)},
    "cylinder": {"s": (0.020, 0.060), "m": (0.030, 0.090), "l": (0.040, 0.130)},
    "cone": {"s": (0.025, 0.060), "m": (0.035, 0.090), "l": (0.050, 0.130)},
    "sphere": {"s": (0.025,), "m": (0.035,), "l": (0.050,)},
    "ellipsoid": {
        "s": (0.020, 0.025, 0.035),
        "m": (0.030, 0.035, 0.050),
        "l": (0.040, 0.050, 0.070),
    },
}

SEGMENTS = 64


def shape_names() -> list[str]:
    """All shape names, e.g. ``['box-l', 'box-m', ..., 'sphere-s']`` (sorted)."""
    return sorted(f"{s}-{z}" for s in SHAPE_PARAMETERS for z in SIZES)


def shape_class(name: str) -> str:
    """The class of a shape name (``"cube-m"`` -> ``"cube"``); other names unchanged."""
    base, _, size = name.rpartition("-")
    return base if base in SHAPE_PARAMETERS and size in SIZES else name


def is_shape_name(name) -> bool:
    return isinstance(name, str) and name in set(shape_names())


def _build(kind: str, params: tuple[float, ...]) -> trimesh.Trimesh:
    if kind == "cube":
        return trimesh.creation.box(extents=(params[0],) * 3)
    if kind == "box":
        return trimesh.creation.box(extents=params)
    if kind == "cylinder":
        return trimesh.creation.cylinder(radius=params[0], height=params[1], sections=SEGMENTS)
    if kind == "cone":
        return trimesh.creation.cone(radius=params[0], height=params[1], sections=SEGMENTS)
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=4, radius=params[0])
    if kind == "ellipsoid":
        m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
        m.apply_scale(params)
        return m
    raise InvalidMeshError(f"unknown shape kind {kind!r}")  # pragma: no cover


def make_shape(name: str) -> trimesh.Trimesh:
    """Build the named shape (e.g. ``"cylinder-m"``), watertight, metres, centred on its COM.

    Raises :class:`~nearcontact.errors.InvalidMeshError` for an unknown name, listing
    the known ones.
    """
    base, _, size = str(name).rpartition("-")
    if base not in SHAPE_PARAMETERS or size not in SIZES:
        raise InvalidMeshError(f"unknown shape {name!r}; known shapes: {', '.join(shape_names())}")
    mesh = _build(base, SHAPE_PARAMETERS[base][size])
    mesh.apply_translation(-np.asarray(mesh.center_mass))
    mesh.metadata["name"] = name
    return mesh
