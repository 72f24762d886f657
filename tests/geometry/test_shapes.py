"""The shape library: names, sizes, watertightness, determinism."""

from __future__ import annotations

import numpy as np
import pytest

import nearcontact as nc
from nearcontact.errors import InvalidMeshError
from nearcontact.geometry.shapes import SHAPE_PARAMETERS, shape_class


def test_names_cover_all_sizes():
    names = nc.shape_names()
    assert len(names) == 6 * 3
    for s in SHAPE_PARAMETERS:
        for z in "sml":
            assert f"{s}-{z}" in names


@pytest.mark.parametrize("name", nc.shape_names())
def test_shape_watertight_centred_and_sized(name):
    m = nc.make_shape(name)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    np.testing.assert_allclose(m.center_mass, 0.0, atol=1e-12)
    assert 0.02 <= m.extents.max() <= 0.14
    if name.endswith("-m"):
        assert 0.05 <= m.extents.max() <= 0.10  # like the paper's real objects


def test_dimensions_documented_values():
    np.testing.assert_allclose(nc.make_shape("cube-m").extents, [0.06] * 3, atol=1e-12)
    np.testing.assert_allclose(nc.make_shape("cylinder-l").extents, [0.08, 0.08, 0.13], atol=1e-12)
    np.testing.assert_allclose(nc.make_shape("ellipsoid-m").extents, [0.06, 0.07, 0.10], atol=1e-12)
    r = np.linalg.norm(nc.make_shape("sphere-s").vertices, axis=1)
    np.testing.assert_allclose(r, 0.025, rtol=1e-3)


def test_deterministic():
    a, b = nc.make_shape("cone-s"), nc.make_shape("cone-s")
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)


def test_unknown_shape():
    with pytest.raises(InvalidMeshError, match="known shapes"):
        nc.make_shape("pyramid-m")


def test_shape_class():
    assert shape_class("cube-m") == "cube" and shape_class("teapot") == "teapot"
