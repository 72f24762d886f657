"""Sample tables, input normalisation and the label transform for the learners.

Sample table
------------
A *sample table* is any mapping ``str -> array-like`` (numpy arrays, h5py datasets,
the lazy reader of :func:`nearcontact.data.store.open_dataset`) whose values support
``len()`` and ``arr[idx]`` with sorted integer index arrays. ``N`` samples:

==================  ======================  ========================================
field               shape / dtype           meaning
==================  ======================  ========================================
sdf                 (N, G, 20, 20) float32  signed distance feature, metres
wedge               (N, G, 600, 20) float32 wedge distance feature, metres, -1 = miss
sdf_orientation     like sdf (optional)     normal alignment (dot product, [-1, 1])
wedge_orientation   like wedge (optional)   idem for the wedge hits
eps                 (N,) float64            the grasp's own epsilon
eps_mean, eps_var   (N,) float64            expected epsilon mean / variance (noise)
object              (N,) str                object name, e.g. "cube-m"
object_class        (N,) str                "cube", "cylinder", "cone", ...
hand                (N,) str                hand name
group               (N,) int64              nominal grasp id
T_object_hand       (N, 4, 4) float         hand pose, object frame, metres
q                   (N, n_dof) float        near-contact joint configuration
success             (N,) bool (optional)    physics shake-test label
==================  ======================  ========================================

plus optional ``attrs`` (a dict with ``config_hash``, ``seed``).

Input normalisation (:class:`FeatureNorm`)
------------------------------------------
A *fixed* scale (default 0.05 m, stored in checkpoints) rather than a fitted one, so
that every fold, a pre-trained model and its fine-tuned copy see the same inputs:
``x_n = clip(x / scale, -clip, clip)`` (``clip = 10``). For the wedge feature a ray
distance is never negative, so any negative entry (the -1 miss marker) becomes
exactly ``-1`` after normalisation while hits map to ``[0, clip]``: misses stay
distinguishable from every hit, including contact (0). Orientation channels (already
in ``[-1, 1]``) are appended unchanged after the distance channels.

Label transform (:class:`LabelTransform`)
-----------------------------------------
Epsilon is right-skewed (many near-zero grasps, a long tail) and its variance spans
orders of magnitude, so regression targets are

    z_k = (log(y_k + c_k) - m_k) / s_k,   k in (mu_eps, sigma^2_eps)

with offsets ``c = (1e-4, 1e-8)`` (about 1/200 of a typical mu_eps of 0.02 and of a
typical variance of 1e-6..1e-4, so zero labels stay finite without flattening the
informative range) and ``m_k``, ``s_k`` the mean and standard deviation of
``log(y_k + c_k)`` over the *training* fold. The inverse is
``y_k = max(exp(clip(z_k, lo_k, hi_k) s_k + m_k) - c_k, 0)``, where ``[lo_k, hi_k]`` is
the range of ``z_k`` over the training fold: a prediction is never outside the labels
the model was trained on. (Without the clip, a CNN meeting features unlike any of its
training fold -- an unseen object -- can extrapolate ``z`` far beyond it, and ``exp``
turns that into an epsilon many times the largest training label: measured on the
Barrett per-variation set with folds by object, one fold of the wedge CNN had an MAE 4x
the constant predictor's.) All reported metrics (MAE of mu_eps and sigma^2_eps) are in
original units after the inverse. Labels must be ``> -c_k``.
Classification labels are ``success`` when the table has it, else
``eps_mean > 0.002`` (the paper's epsilon threshold, IV-B / V-B.1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import DatasetError, InputShapeError, require_extra

FEATURES = ("sdf", "wedge")
#: the paper's epsilon threshold for a successful grasp (V-B.1)
SUCCESS_THRESHOLD = 0.002
#: default label offsets c for (mu_eps, sigma^2_eps)
LABEL_OFFSETS = (1e-4, 1e-8)
#: default fixed feature scale (metres)
FEATURE_SCALE = 0.05


# --------------------------------------------------------------------------- access


def take(arr, indices) -> np.ndarray:
    """``arr[indices]`` as a numpy array for any sample-table column.

    ``indices`` ``(n,)`` int (any order, repeats allowed). h5py-like columns are read
    with one sorted, de-duplicated index (or one slice when the indices are dense)
    and reordered in memory.
    """
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    if isinstance(arr, np.ndarray):
        return arr[idx]
    n = len(arr)
    if idx.size == 0:
        first = np.asarray(arr[0:0])
        return first
    if idx.min() < 0 or idx.max() >= n:
        raise InputShapeError(f"index out of range for a column of length {n}")
    uniq, inverse = np.unique(idx, return_inverse=True)
    lo, hi = int(uniq[0]), int(uniq[-1]) + 1
    if hi - lo <= 2 * len(uniq):
        block = np.asarray(arr[lo:hi])
        return block[idx - lo]
    return np.asarray(arr[uniq])[inverse]


def as_str_array(values) -> np.ndarray:
    """Decode a column of names (str or bytes) into a numpy ``str`` array."""
    a = np.asarray(values)
    if a.dtype.kind in ("S", "O"):
        a = np.array([v.decode() if isinstance(v, bytes) else str(v) for v in a.reshape(-1)])
    return a.astype(str)


def table_len(table) -> int:
    """Number of samples ``N`` of a sample table (from its ``eps_mean`` or any column)."""
    for key in ("eps_mean", "eps", "object", "sdf", "wedge"):
        if key in table:
            return len(table[key])
    for key in table:
        return len(table[key])
    raise DatasetError("sample table is empty (no fields)")


def require_fields(table, fields) -> int:
    """Check that ``table`` has ``fields`` of a common length; return ``N``."""
    missing = [f for f in fields if f not in table]
    if missing:
        raise DatasetError(
            f"sample table lacks field(s) {missing}; it has {sorted(map(str, table.keys()))}"
        )
    n = table_len(table)
    for f in fields:
        if len(table[f]) != n:
            raise DatasetError(f"field {f!r} has {len(table[f])} rows, expected {n}")
    return n


def check_indices(indices, n: int, name: str = "indices") -> np.ndarray:
    idx = np.asarray(indices)
    if idx.ndim != 1 or (idx.size and idx.dtype.kind not in "iu"):
        raise InputShapeError(f"{name} must be a 1-D integer array, got {idx.dtype} {idx.shape}")
    idx = idx.astype(np.int64)
    if idx.size == 0:
        raise InputShapeError(f"{name} is empty")
    if idx.min() < 0 or idx.max() >= n:
        raise InputShapeError(f"{name} out of range [0, {n}): min {idx.min()}, max {idx.max()}")
    return idx


class IndexedColumn:
    """A lazy view ``column[indices]``: supports ``len``, ``[idx]`` and ``np.asarray``."""

    def __init__(self, column, indices):
        self.column = column
        self.indices = np.asarray(indices, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.indices)

    @property
    def shape(self):
        return (len(self.indices),) + tuple(np.shape(self.column[0:1])[1:])

    def __getitem__(self, item):
        if isinstance(item, slice):
            return take(self.column, self.indices[item])
        if np.isscalar(item):
            return take(self.column, self.indices[[int(item)]])[0]
        return take(self.column, self.indices[np.asarray(item, dtype=np.int64)])

    def __array__(self, dtype=None, copy=None):
        a = take(self.column, self.indices)
        return a if dtype is None else a.astype(dtype)


class TableView(dict):
    """Rows ``indices`` of a sample table, lazily (no column is read until indexed)."""

    def __init__(self, table, indices):
        idx = check_indices(indices, table_len(table))
        super().__init__({k: IndexedColumn(table[k], idx) for k in table.keys()})
        self.attrs = dict(getattr(table, "attrs", {}) or {})


def subset_table(table, indices) -> dict:
    """Rows ``indices`` of a sample table, read into memory (a dict of numpy arrays)."""
    idx = check_indices(indices, table_len(table))
    return {k: take(table[k], idx) for k in table.keys()}


def concat_tables(*tables) -> dict:
    """Concatenate in-memory sample tables over their common fields."""
    if not tables:
        raise DatasetError("concat_tables needs at least one table")
    common = [k for k in tables[0].keys() if all(k in t for t in tables[1:])]
    return {k: np.concatenate([np.asarray(t[k]) for t in tables], axis=0) for k in common}


# ----------------------------------------------------------------------- features


@dataclass
class FeatureNorm:
    """Fixed-scale input normalisation (see the module docstring).

    feature : "sdf" or "wedge"; scale : metres; clip : bound in normalised units;
    orientation : append ``<feature>_orientation`` channels.
    """

    feature: str = "sdf"
    scale: float = FEATURE_SCALE
    clip: float = 10.0
    orientation: bool = False

    def __post_init__(self):
        if self.feature not in FEATURES:
            raise DatasetError(f"feature must be one of {FEATURES}, got {self.feature!r}")
        if not (self.scale > 0 and self.clip > 0):
            raise DatasetError(f"FeatureNorm scale and clip must be > 0, got {self}")

    @property
    def fields(self) -> list[str]:
        return [self.feature] + ([f"{self.feature}_orientation"] if self.orientation else [])

    def apply(self, x: np.ndarray, orientation: np.ndarray | None = None) -> np.ndarray:
        """Normalise ``x`` ``(B, G, H, W)`` metres -> ``(B, C, H, W)`` float32."""
        x = np.asarray(x, dtype=np.float32)
        if x.ndim != 4:
            raise InputShapeError(f"{self.feature} feature must be (B, G, H, W), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise InputShapeError(f"{self.feature} feature contains non-finite entries")
        out = np.clip(x / np.float32(self.scale), -self.clip, self.clip).astype(np.float32)
        if self.feature == "wedge":
            out[x < 0] = -1.0
        if self.orientation:
            if orientation is None:
                raise InputShapeError(f"{self.feature}_orientation channels are required")
            o = np.asarray(orientation, dtype=np.float32)
            if o.shape != x.shape:
                raise InputShapeError(
                    f"{self.feature}_orientation shape {o.shape} != feature shape {x.shape}"
                )
            out = np.concatenate([out, np.clip(o, -1.0, 1.0)], axis=1)
        return out

    def to_dict(self) -> dict:
        return {
            "feature": self.feature,
            "scale": float(self.scale),
            "clip": float(self.clip),
            "orientation": bool(self.orientation),
        }

    @classmethod
    def from_dict(cls, d: dict) -> FeatureNorm:
        return cls(
            feature=str(d["feature"]),
            scale=float(d["scale"]),
            clip=float(d["clip"]),
            orientation=bool(d["orientation"]),
        )


def feature_shape(table, norm: FeatureNorm) -> tuple[int, int, int]:
    """``(C, H, W)`` of the normalised input for ``table``."""
    require_fields(table, norm.fields)
    shp = tuple(np.shape(table[norm.feature][0:1]))
    if len(shp) != 4:
        raise DatasetError(f"field {norm.feature!r} must be (N, G, H, W), got rows of {shp[1:]}")
    _, g, h, w = shp
    return (g * (2 if norm.orientation else 1), h, w)


#: inputs larger than this many bytes are staged in a disk-backed memory map instead of
#: RAM (a ``paper``-preset wedge set is ~20 GB); override with NEARCONTACT_MAX_INMEMORY_GB
MAX_INMEMORY_BYTES = 4 * 1024**3


def _input_buffer(shape, dtype=np.float32) -> np.ndarray:
    """An array for ``shape``: in RAM, or an unlinked temporary memory map if large."""
    import os
    import tempfile

    dtype = np.dtype(dtype)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    limit = (
        float(os.environ.get("NEARCONTACT_MAX_INMEMORY_GB", MAX_INMEMORY_BYTES / 1024**3)) * 1024**3
    )
    if nbytes <= limit:
        return np.empty(shape, dtype=dtype)
    fd, path = tempfile.mkstemp(prefix="nearcontact-inputs-", suffix=".npy")
    os.close(fd)
    try:
        arr = np.lib.format.open_memmap(path, mode="w+", dtype=dtype, shape=tuple(shape))
    finally:
        os.unlink(path)  # the mapping keeps the data alive; nothing is left on disk
    return arr


def load_features(table, indices, norm: FeatureNorm, chunk: int = 2048) -> np.ndarray:
    """Normalised inputs ``(n, C, H, W)`` float32 for rows ``indices``, read chunkwise.

    Inputs larger than :data:`MAX_INMEMORY_BYTES` go to a disk-backed memory map (the
    page cache then holds what fits), so paper-sized wedge sets train on a 24 GB machine.
    """
    idx = check_indices(indices, require_fields(table, norm.fields))
    C, H, W = feature_shape(table, norm)
    out = _input_buffer((len(idx), C, H, W))
    for s in range(0, len(idx), chunk):
        sl = idx[s : s + chunk]
        x = take(table[norm.feature], sl)
        o = take(table[f"{norm.feature}_orientation"], sl) if norm.orientation else None
        out[s : s + len(sl)] = norm.apply(x, o)
    return out


def load_input_tensor(table, indices, norm: FeatureNorm, *, bf16: bool = False, chunk: int = 2048):
    """Normalised inputs of rows ``indices`` as one torch tensor for training.

    Shape ``(n, C, H, W)`` in ``channels_last`` memory format (stored ``(n, H, W, C)``,
    what oneDNN's convolutions read fastest), float32, or bfloat16 with ``bf16`` (the
    rounding bf16 autocast applies to the first convolution's input anyway, at half
    the memory). Read chunkwise; above :data:`MAX_INMEMORY_BYTES` the storage is a
    disk-backed memory map, as in :func:`load_features`.
    """
    torch = require_extra("torch", "torch")
    idx = check_indices(indices, require_fields(table, norm.fields))
    C, H, W = feature_shape(table, norm)
    buf = _input_buffer((len(idx), H, W, C), np.uint16 if bf16 else np.float32)
    t = torch.from_numpy(buf)
    if bf16:
        t = t.view(torch.bfloat16)
    for s in range(0, len(idx), chunk):
        sl = idx[s : s + chunk]
        x = take(table[norm.feature], sl)
        o = take(table[f"{norm.feature}_orientation"], sl) if norm.orientation else None
        block = torch.from_numpy(norm.apply(x, o)).permute(0, 2, 3, 1)
        t[s : s + len(sl)] = block.to(t.dtype)
    return t.permute(0, 3, 1, 2)


def load_pose_inputs(table, indices) -> np.ndarray:
    """:func:`~nearcontact.learn.models.pose_inputs` for rows ``indices``."""
    from .models import pose_inputs

    idx = check_indices(indices, require_fields(table, ["T_object_hand", "q"]))
    return pose_inputs(take(table["T_object_hand"], idx), take(table["q"], idx))


# ------------------------------------------------------------------------- labels


def regression_labels(table, indices) -> np.ndarray:
    """``(n, 2)`` float64: ``[eps_mean, eps_var]`` in original units."""
    idx = check_indices(indices, require_fields(table, ["eps_mean", "eps_var"]))
    y = np.stack([take(table["eps_mean"], idx), take(table["eps_var"], idx)], axis=1).astype(
        np.float64
    )
    if not np.all(np.isfinite(y)):
        raise DatasetError("eps_mean / eps_var contain non-finite labels")
    return y


def success_labels(table, indices, threshold: float = SUCCESS_THRESHOLD) -> np.ndarray:
    """``(n,)`` bool: ``success`` if present, else ``eps_mean > threshold``."""
    n = table_len(table)
    idx = check_indices(indices, n)
    if "success" in table:
        return np.asarray(take(table["success"], idx)).astype(bool)
    require_fields(table, ["eps_mean"])
    return np.asarray(take(table["eps_mean"], idx)) > threshold


@dataclass
class LabelTransform:
    """Log-normalisation of regression labels (see the module docstring).

    ``offsets``, ``mean``, ``std`` have one entry per output (mu_eps, sigma^2_eps);
    ``lo``, ``hi`` (same length, or empty: no clip, transforms saved before the clip
    existed) the range of the normalised training labels, to which :meth:`inverse`
    clips. ``kind="identity"`` is used for classification (no transform).
    """

    kind: str = "log"
    offsets: tuple = LABEL_OFFSETS
    mean: tuple = field(default_factory=lambda: (0.0, 0.0))
    std: tuple = field(default_factory=lambda: (1.0, 1.0))
    lo: tuple = ()
    hi: tuple = ()

    @classmethod
    def fit(cls, y, offsets=LABEL_OFFSETS) -> LabelTransform:
        """Fit on training labels ``y`` ``(N, k)`` in original units."""
        y = np.asarray(y, dtype=np.float64)
        if y.ndim != 2 or y.shape[1] != len(offsets) or len(y) == 0:
            raise InputShapeError(f"labels must be (N, {len(offsets)}) with N > 0, got {y.shape}")
        c = np.asarray(offsets, dtype=np.float64)
        cls._check(y, c)
        ly = np.log(y + c)
        std = ly.std(axis=0)
        std = np.where(std > 1e-12, std, 1.0)
        mean = ly.mean(0)
        z = (ly - mean) / std
        return cls(
            "log",
            tuple(map(float, c)),
            tuple(map(float, mean)),
            tuple(map(float, std)),
            tuple(map(float, z.min(0))),
            tuple(map(float, z.max(0))),
        )

    @classmethod
    def identity(cls) -> LabelTransform:
        return cls("identity", (), (), ())

    @staticmethod
    def _check(y, c):
        bad = ~(y > -c)
        if bad.any():
            i, k = np.argwhere(bad)[0]
            raise InputShapeError(
                f"label {('eps_mean', 'eps_var')[k] if k < 2 else k} of sample {i} is "
                f"{y[i, k]!r}; log transform needs labels > -{c[k]:g}"
            )

    def forward(self, y) -> np.ndarray:
        """Original units ``(N, k)`` -> normalised ``(N, k)`` float64."""
        y = np.asarray(y, dtype=np.float64)
        if self.kind == "identity":
            return y
        c = np.asarray(self.offsets)
        self._check(y.reshape(-1, len(c)), c)
        return (np.log(y + c) - np.asarray(self.mean)) / np.asarray(self.std)

    def inverse(self, z) -> np.ndarray:
        """Normalised ``(N, k)`` -> original units ``(N, k)`` float64: ``z`` clipped to the
        training range (``lo``, ``hi``, when set), the result clipped at 0."""
        z = np.asarray(z, dtype=np.float64)
        if self.kind == "identity":
            return z
        if self.lo:
            z = np.clip(z, np.asarray(self.lo), np.asarray(self.hi))
        y = np.exp(z * np.asarray(self.std) + np.asarray(self.mean)) - np.asarray(self.offsets)
        return np.maximum(y, 0.0)

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "offsets": [float(v) for v in self.offsets],
            "mean": [float(v) for v in self.mean],
            "std": [float(v) for v in self.std],
            "lo": [float(v) for v in self.lo],
            "hi": [float(v) for v in self.hi],
        }

    @classmethod
    def from_dict(cls, d: dict) -> LabelTransform:
        if d.get("kind") not in ("log", "identity"):
            raise DatasetError(f"unknown label transform kind {d.get('kind')!r}")
        lo, hi = tuple(d.get("lo", ())), tuple(d.get("hi", ()))
        if len(lo) != len(hi) or (lo and len(lo) != len(d["offsets"])):
            raise DatasetError(f"label transform range lo={lo} hi={hi} does not fit its offsets")
        return cls(d["kind"], tuple(d["offsets"]), tuple(d["mean"]), tuple(d["std"]), lo, hi)


# ---------------------------------------------------------------------- synthetic


def make_synthetic_table(
    n: int = 256,
    n_grids: int = 2,
    *,
    n_objects: int = 4,
    n_dof: int = 2,
    rays: int = 30,
    hw: int = 20,
    wedge: bool = True,
    seed: int = 0,
) -> dict:
    """A small sample table whose labels are a deterministic function of the features.

    For tests, benchmarks and smoke runs of the CLI. Each sample's SDF channels are
    planes ``a_g + b_g * u + c_g * v`` (metres, ``u, v`` in [0, 1]); the labels are

        eps_mean = 0.03 * sigmoid((0.012 - mean(sdf)) / 0.004)
        eps_var  = (0.2 * eps_mean) ** 2

    and the wedge rays of a grid point read ``sdf + 0.002 * r`` (``r`` the ray index),
    a miss (-1) where ``sdf > 0.04``. ``eps`` equals ``eps_mean`` times a factor in
    [0.8, 1.2]. Objects ``obj-0 .. obj-{n_objects-1}`` cycle over the classes "cube",
    "cylinder", "cone", "sphere"; ``group`` holds blocks of 8 consecutive samples.
    """
    from ..conventions import make_transform, rpy_to_matrix

    rng = np.random.default_rng(seed)
    u = np.linspace(0.0, 1.0, hw, dtype=np.float32)
    a = rng.uniform(0.0, 0.04, (n, n_grids, 1, 1)).astype(np.float32)
    b = rng.uniform(-0.01, 0.01, (n, n_grids, 1, 1)).astype(np.float32)
    c = rng.uniform(-0.01, 0.01, (n, n_grids, 1, 1)).astype(np.float32)
    sdf = (a + b * u[None, None, :, None] + c * u[None, None, None, :]).astype(np.float32)
    m = sdf.reshape(n, -1).mean(1).astype(np.float64)
    eps_mean = 0.03 / (1.0 + np.exp(-(0.012 - m) / 0.004))
    t = {
        "sdf": sdf,
        "eps_mean": eps_mean,
        "eps_var": (0.2 * eps_mean) ** 2,
        "eps": eps_mean * rng.uniform(0.8, 1.2, n),
    }
    if wedge:
        r = (0.002 * np.arange(rays, dtype=np.float32))[None, None, None, :, None]
        w = sdf[:, :, :, None, :] + r
        w = np.where(sdf[:, :, :, None, :] > 0.04, np.float32(-1.0), w)
        t["wedge"] = w.reshape(n, n_grids, hw * rays, hw).astype(np.float32)
    classes = np.array(["cube", "cylinder", "cone", "sphere"])
    obj = np.arange(n) % n_objects
    t["object"] = np.array([f"obj-{i}" for i in obj])
    t["object_class"] = classes[obj % len(classes)]
    t["hand"] = np.array(["synthetic"] * n)
    t["group"] = (np.arange(n) // 8).astype(np.int64)
    rot = rpy_to_matrix(rng.normal(0.0, 0.3, (n, 3)))
    t["T_object_hand"] = make_transform(rot, rng.normal(0.0, 0.05, (n, 3)))
    t["q"] = rng.uniform(0.0, 1.0, (n, n_dof))
    return t
