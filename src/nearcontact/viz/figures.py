"""Headless figures (matplotlib, Agg backend): TSDF slices and distance maps.

The distance colour map follows the paper's Fig. 1: black where the hand touches
the object (distance 0), through dark red to orange for far points; points inside
the object (negative signed distance) are shown in blue shades, and wedge rays that
miss the object (value -1) in a distinct light grey (:data:`MISS_COLOR`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

MISS_COLOR = (0.82, 0.85, 0.90)
INSIDE_COLOR = (0.15, 0.35, 0.85)


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def distance_colormap():
    """The near-contact colour map: 0 m black -> far orange (a matplotlib colormap)."""
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list(
        "nearcontact", [(0.0, (0, 0, 0)), (0.35, (0.55, 0.1, 0.0)), (1.0, (1.0, 0.62, 0.1))]
    )


def distance_to_rgb(values, vmax: float, miss_value: float | None = -1.0) -> np.ndarray:
    """Map distances ``(...)`` metres to RGB ``(..., 3)`` floats in [0, 1].

    ``[0, vmax]`` uses :func:`distance_colormap`; negative (inside) values use a blue
    ramp; entries equal to ``miss_value`` (wedge misses) get :data:`MISS_COLOR`.
    """
    v = np.asarray(values, dtype=np.float64)
    cmap = distance_colormap()
    rgb = cmap(np.clip(v / max(vmax, 1e-12), 0.0, 1.0))[..., :3]
    inside = v < 0
    if miss_value is not None:
        miss = v == miss_value
        inside &= ~miss
    depth = np.clip(-v / max(vmax, 1e-12), 0, 1)[..., None]
    rgb = np.where(inside[..., None], (1 - depth) * np.array(INSIDE_COLOR) + depth * 0.1, rgb)
    if miss_value is not None:
        rgb = np.where(miss[..., None], np.array(MISS_COLOR), rgb)
    return rgb


def save_sdf_slice(sdf, path, *, axis: int = 2, coordinate: float = 0.0, title: str | None = None):
    """Write a PNG of the TSDF on the plane ``x[axis] = coordinate`` (metres)."""
    plt = _plt()
    idx = int(round((coordinate - sdf.origin[axis]) / sdf.voxel_size))
    idx = min(max(idx, 0), sdf.shape[axis] - 1)
    sl = np.take(sdf.values, idx, axis=axis)
    other = [a for a in range(3) if a != axis]
    lo = sdf.origin[other]
    hi = lo + (np.asarray(sdf.shape)[other] - 1) * sdf.voxel_size
    fig, ax = plt.subplots(figsize=(6, 5), dpi=100)
    vmax = float(np.abs(sl).max()) or 1.0
    im = ax.imshow(
        sl.T,
        origin="lower",
        extent=(lo[0], hi[0], lo[1], hi[1]),
        cmap="RdBu",
        vmin=-vmax,
        vmax=vmax,
    )
    ax.contour(
        np.linspace(lo[0], hi[0], sl.shape[0]),
        np.linspace(lo[1], hi[1], sl.shape[1]),
        sl.T,
        levels=[0.0],
        colors="k",
    )
    names = "xyz"
    ax.set_xlabel(f"{names[other[0]]} (m)")
    ax.set_ylabel(f"{names[other[1]]} (m)")
    ax.set_title(title or "TSDF slice")
    fig.colorbar(im, ax=ax, label="signed distance (m), negative inside")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return Path(path)
