"""Tiling per-grid feature maps into one 2D image, and rendering to PNG.

Channel order
    Grid ``g`` of a feature array ``(B, G, H, W)`` is ``hand.grids[g]`` — the order of
    the hand's grid spec (for the built-ins, the order of their shipped grid spec,
    printed by ``nearcontact hand check``). The CNNs take this ``(G, H, W)`` stack as
    channels.

Tiling
    :func:`tile_features` lays the ``G`` maps out row-major on a ``rows x cols`` grid
    (default ``cols = ceil(sqrt(G))``), map ``g`` at tile ``(g // cols, g % cols)``,
    separated by ``pad`` pixels of ``fill`` (NaN by default, drawn white); unused
    tiles are ``fill``. The result is ``(B, rows * H + (rows - 1) * pad, cols * W + ...)``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import InputShapeError


def tile_features(
    features, cols: int | None = None, pad: int = 1, fill: float = np.nan
) -> np.ndarray:
    """Tile ``(G, H, W)`` or ``(B, G, H, W)`` maps into ``(rows*H+..., cols*W+...)`` images."""
    f = np.asarray(features)
    single = f.ndim == 3
    if single:
        f = f[None]
    if f.ndim != 4:
        raise InputShapeError(f"features must be (G, H, W) or (B, G, H, W), got {f.shape}")
    B, G, H, W = f.shape
    cols = cols or math.ceil(math.sqrt(G))
    rows = math.ceil(G / cols)
    out = np.full(
        (B, rows * H + (rows - 1) * pad, cols * W + (cols - 1) * pad), fill, dtype=np.float32
    )
    for g in range(G):
        r, c = divmod(g, cols)
        out[:, r * (H + pad) : r * (H + pad) + H, c * (W + pad) : c * (W + pad) + W] = f[:, g]
    return out[0] if single else out


def save_feature_png(
    features,
    path,
    *,
    grid_names=None,
    vmax: float | None = None,
    miss_value: float | None = -1.0,
    title: str | None = None,
    cols: int | None = None,
):
    """Render ``(G, H, W)`` maps (one configuration) to a PNG: per-grid panels + the tiled image.

    Colours as the paper's Fig. 1: black = touching, orange = far; misses
    (``miss_value``) light grey; inside the object (negative) blue.
    """
    from ..viz.figures import _plt, distance_to_rgb

    f = np.asarray(features, dtype=np.float64)
    if f.ndim != 3:
        raise InputShapeError(f"save_feature_png takes one configuration (G, H, W), got {f.shape}")
    G = f.shape[0]
    valid = f[np.isfinite(f) & (f != miss_value if miss_value is not None else True)]
    if vmax is None:
        vmax = float(np.percentile(np.abs(valid), 99)) if valid.size else 1.0
        vmax = vmax or 1.0
    plt = _plt()
    cols = cols or math.ceil(math.sqrt(G))
    rows = math.ceil(G / cols)
    aspect = f.shape[1] / f.shape[2]
    fig = plt.figure(figsize=(3.0 * cols + 3.5, max(2.2 * rows * min(aspect, 3), 3)), dpi=100)
    gs = fig.add_gridspec(rows, cols + 2)
    for g in range(G):
        r, c = divmod(g, cols)
        ax = fig.add_subplot(gs[r, c])
        ax.imshow(distance_to_rgb(f[g], vmax, miss_value), interpolation="nearest", aspect="auto")
        ax.set_title(grid_names[g] if grid_names is not None else f"grid {g}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    tiled = tile_features(f, cols=cols, pad=1, fill=np.nan)
    rgb = distance_to_rgb(np.nan_to_num(tiled, nan=0.0), vmax, miss_value)
    rgb[np.isnan(tiled)] = 1.0
    ax = fig.add_subplot(gs[:, cols:])
    ax.imshow(rgb, interpolation="nearest", aspect="auto")
    ax.set_title("tiled", fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    from ..viz.figures import distance_colormap

    fig.colorbar(
        ScalarMappable(Normalize(0, vmax), distance_colormap()), ax=ax, label="distance (m)"
    )
    if title:
        fig.suptitle(title, fontsize=10)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return Path(path)
