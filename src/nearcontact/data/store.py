"""Dataset storage: HDF5 shards, an atomic manifest, a lazy reader and a torch Dataset.

Directory layout
----------------
::

    DIR/manifest.json          provenance + the list of complete shards (sha256, counts)
    DIR/shards/<task>.h5       one HDF5 file per task (one hand, one object, a range of
                               nominal grasps), written as <task>.h5.tmp-<pid> then
                               fsynced and os.replace()d to its final name
    DIR/.lock                  held (flock) by a running `generate`

A file under ``shards/`` with its final name is always complete (the rename is
atomic and happens after fsync); the manifest lists a shard only after the rename.

Per sample fields
-----------------
``N`` samples of one hand (``G`` grids, ``n_dof`` DOFs), see :data:`FIELDS`:

==================  ==========================  ==================================================
field               shape, dtype                meaning
==================  ==========================  ==================================================
sdf                 (N, G, 20, 20) float32      signed distance feature (metres), optional
wedge               (N, G, 600, 20) float32     wedge feature (metres, -1 = miss), optional
sdf_orientation     (N, G, 20, 20) float32      optional orientation channels for ``sdf``
wedge_orientation   (N, G, 600, 20) float32     optional orientation channels for ``wedge``
temporal_sdf        (N, T, G, 20, 20) float32   optional SDF feature along the closing trajectory
eps                 (N,) float64                the grasp's own epsilon after closing
eps_reason          (N,) str                    why ``eps`` is what it is ("ok", "too few contacts", ...)
eps_mean            (N,) float64                expected epsilon (mean over the label's variations)
eps_var             (N,) float64                variance of epsilon over those variations
object              (N,) str                    object name ("cube-m" or file stem)
object_class        (N,) str                    object class ("cube", ...; the name for mesh files)
hand                (N,) str                    hand name
group               (N,) int64                  nominal grasp id, unique across the dataset
variation           (N,) int64                  index of the noisy variation within its group
T_object_hand       (N, 4, 4) float64           hand pose in the object frame (metres)
q0                  (N, n_dof) float64          pre-shape (noisy) joint values
q                   (N, n_dof) float64          near-contact joint values (features computed here)
q_final             (N, n_dof) float64          joint values after closing
success             (N,) bool                   optional physics label: the shake test held the object
shake_reason        (N,) str                    optional, the shake test's outcome ("held", "dropped", ...)
==================  ==========================  ==================================================

Strings are stored as fixed-length UTF-8 bytes (compressible) and returned as numpy
``str`` arrays by the reader.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections import OrderedDict
from pathlib import Path

import numpy as np

from ..errors import DatasetError, require_extra

#: field -> (dtype, per-sample shape description, optional?)
FIELDS: dict[str, tuple[str, str, bool]] = {
    "sdf": ("float32", "(G, 20, 20)", True),
    "wedge": ("float32", "(G, 20*n_rays, 20)", True),
    "sdf_orientation": ("float32", "(G, 20, 20)", True),
    "wedge_orientation": ("float32", "(G, 20*n_rays, 20)", True),
    "temporal_sdf": ("float32", "(T, G, 20, 20)", True),
    "eps": ("float64", "()", False),
    "eps_reason": ("str", "()", False),
    "eps_mean": ("float64", "()", False),
    "eps_var": ("float64", "()", False),
    "object": ("str", "()", False),
    "object_class": ("str", "()", False),
    "hand": ("str", "()", False),
    "group": ("int64", "()", False),
    "variation": ("int64", "()", False),
    "T_object_hand": ("float64", "(4, 4)", False),
    "q0": ("float64", "(n_dof,)", False),
    "q": ("float64", "(n_dof,)", False),
    "q_final": ("float64", "(n_dof,)", False),
    "success": ("bool", "()", True),
    "shake_reason": ("str", "()", True),
}
#: the feature fields (large, written batch by batch)
FEATURE_FIELDS = ("sdf", "wedge", "sdf_orientation", "wedge_orientation", "temporal_sdf")
#: fields stored as strings
STRING_FIELDS = ("eps_reason", "object", "object_class", "hand", "shake_reason")

#: minimum byte width of string columns (later batches must fit the first's width)
STRING_WIDTH = 128

MANIFEST = "manifest.json"
SHARD_DIR = "shards"
FORMAT = "nearcontact-dataset"
FORMAT_VERSION = 1


# --------------------------------------------------------------------------- low level


def fsync_dir(path) -> None:
    """fsync a directory so a rename inside it is durable (no-op where unsupported)."""
    try:
        fd = os.open(str(path), os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def sha256_file(path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            b = f.read(chunk)
            if not b:
                break
            h.update(b)
    return h.hexdigest()


def write_json_atomic(path, obj) -> None:
    """Write ``obj`` as JSON to ``path`` atomically (tmp file, fsync, os.replace)."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=1, sort_keys=True, default=str)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    fsync_dir(path.parent)


def read_manifest(root) -> dict:
    """Read ``root/manifest.json``; :class:`DatasetError` naming the file if unusable."""
    path = Path(root) / MANIFEST
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise DatasetError(f"{path}: not a nearcontact dataset (no manifest.json)") from None
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read manifest: {exc}") from exc
    try:
        m = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: corrupt manifest (invalid JSON: {exc})") from exc
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        raise DatasetError(f"{path}: not a nearcontact dataset manifest")
    if m.get("format_version") != FORMAT_VERSION:
        raise DatasetError(
            f"{path}: dataset format version {m.get('format_version')} is not supported "
            f"(this nearcontact reads version {FORMAT_VERSION})"
        )
    return m


def _encode_str(values) -> np.ndarray:
    enc = [str(v).encode("utf-8") for v in np.asarray(values, dtype=object).reshape(-1)]
    width = max([len(e) for e in enc] + [1])
    return np.array(enc, dtype=f"S{width}")


class ShardWriter:
    """Write one shard under a temporary name; :meth:`commit` makes it final.

    ``append(columns)`` adds a batch of samples (a dict field -> array with the batch
    first); columns are created on the first append (chunked, compressed, growable).
    ``commit()`` flushes, fsyncs, renames to ``final_path`` and returns
    ``(sha256, n_samples, n_bytes)``. Leaving the context without commit removes the
    temporary file.
    """

    def __init__(
        self, final_path, attrs: dict, *, compression="gzip", level=4, chunk_bytes=1 << 18
    ):
        import h5py

        self.final_path = Path(final_path)
        self.tmp_path = self.final_path.with_name(f"{self.final_path.name}.tmp-{os.getpid()}")
        self.compression = None if compression == "none" else compression
        self.level = level if compression == "gzip" else None
        self.chunk_bytes = chunk_bytes
        self.n = None
        self._h5 = h5py.File(self.tmp_path, "w", libver=("earliest", "v110"))
        for k, v in attrs.items():
            self._h5.attrs[k] = v
        self._committed = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if not self._committed:
            self.abort()
        return False

    def abort(self) -> None:
        with contextlib.suppress(Exception):
            self._h5.close()
        with contextlib.suppress(OSError):
            self.tmp_path.unlink()

    def append(self, columns: dict) -> None:
        n_batch = None
        for name, value in columns.items():
            arr = _encode_str(value) if name in STRING_FIELDS else np.ascontiguousarray(value)
            if n_batch is None:
                n_batch = len(arr)
            elif len(arr) != n_batch:
                raise DatasetError(
                    f"shard {self.final_path.name}: column {name} has {len(arr)} rows, expected {n_batch}"
                )
            if name not in self._h5:
                row = arr.shape[1:]
                chunk_rows = max(1, min(1024, self.chunk_bytes // max(arr[0:1].nbytes, 1)))
                kw = {}
                if self.compression:
                    kw = {"compression": self.compression, "shuffle": True}
                    if self.level is not None:
                        kw["compression_opts"] = self.level
                if arr.dtype.kind == "S":
                    # fixed width chosen up front so later batches fit
                    arr = arr.astype(f"S{max(STRING_WIDTH, arr.dtype.itemsize)}")
                self._h5.create_dataset(
                    name,
                    shape=(0,) + row,
                    maxshape=(None,) + row,
                    dtype=arr.dtype,
                    chunks=(chunk_rows,) + row,
                    **kw,
                )
            ds = self._h5[name]
            if arr.dtype.kind == "S" and arr.dtype.itemsize > ds.dtype.itemsize:
                raise DatasetError(
                    f"shard {self.final_path.name}: string in {name} longer than {ds.dtype.itemsize} bytes"
                )
            n0 = ds.shape[0]
            ds.resize(n0 + len(arr), axis=0)
            ds[n0:] = arr
        if n_batch is not None:
            lens = {self._h5[k].shape[0] for k in columns}
            self.n = lens.pop() if len(lens) == 1 else None

    def commit(self) -> tuple[str, int, int]:
        names = list(self._h5.keys())
        lens = {self._h5[k].shape[0] for k in names}
        if len(lens) != 1:
            raise DatasetError(
                f"shard {self.final_path.name}: columns of unequal length {sorted(lens)}"
            )
        n = lens.pop()
        self._h5.attrs["n_samples"] = n
        self._h5.flush()
        self._h5.close()
        with open(self.tmp_path, "rb+") as f:
            os.fsync(f.fileno())
        digest = sha256_file(self.tmp_path)
        size = self.tmp_path.stat().st_size
        os.replace(self.tmp_path, self.final_path)
        fsync_dir(self.final_path.parent)
        self._committed = True
        return digest, int(n), int(size)


# ------------------------------------------------------------------------------ reader


class _FileCache:
    """Opened h5py files, reopened after a fork (DataLoader workers), LRU-bounded."""

    def __init__(self, max_open: int = 32):
        self.max_open = max_open
        self._files: OrderedDict[str, object] = OrderedDict()
        self._pid = os.getpid()

    def get(self, path: str):
        import h5py

        if os.getpid() != self._pid:
            self._files = OrderedDict()
            self._pid = os.getpid()
        f = self._files.get(path)
        if f is not None:
            self._files.move_to_end(path)
            return f
        try:
            f = h5py.File(path, "r")
        except (OSError, ValueError) as exc:
            raise DatasetError(f"{path}: cannot open shard (corrupt or truncated?): {exc}") from exc
        self._files[path] = f
        while len(self._files) > self.max_open:
            _, old = self._files.popitem(last=False)
            with contextlib.suppress(Exception):
                old.close()
        return f

    def close(self):
        for f in self._files.values():
            with contextlib.suppress(Exception):
                f.close()
        self._files.clear()

    def __getstate__(self):
        return {"max_open": self.max_open}

    def __setstate__(self, state):
        self.__init__(state["max_open"])


class LazyColumn:
    """One field of a per-hand table, concatenated over shards, read on demand.

    Supports ``len``, ``.shape``, ``.dtype``, ``col[i]``, ``col[a:b]`` and
    ``col[indices]`` (any 1-D int array; sorted ones read each shard once), and
    ``np.asarray(col)`` (reads everything: use for small columns only).
    """

    def __init__(self, name, paths, counts, cache: _FileCache):
        self.name = name
        self.paths = list(paths)
        self.counts = np.asarray(counts, dtype=np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(self.counts)])
        self._cache = cache
        ds = self._dataset(0)
        self._row_shape = tuple(ds.shape[1:])
        self._raw_dtype = ds.dtype
        self.is_str = name in STRING_FIELDS

    def _dataset(self, k):
        f = self._cache.get(self.paths[k])
        try:
            return f[self.name]
        except KeyError:
            raise DatasetError(f"{self.paths[k]}: shard lacks field {self.name!r}") from None

    def __len__(self):
        return int(self.offsets[-1])

    @property
    def shape(self):
        return (len(self),) + self._row_shape

    @property
    def dtype(self):
        return np.dtype(str) if self.is_str else self._raw_dtype

    def _decode(self, a):
        if self.is_str:
            return np.char.decode(a, "utf-8").astype(str)
        return a

    def _read(self, idx: np.ndarray) -> np.ndarray:
        out = np.empty((len(idx),) + self._row_shape, dtype=self._raw_dtype)
        if len(idx) == 0:
            return out
        shard = np.searchsorted(self.offsets, idx, side="right") - 1
        order = np.argsort(idx, kind="stable")
        for k in np.unique(shard):
            sel = order[shard[order] == k]  # positions, increasing in idx
            local = idx[sel] - self.offsets[k]
            uniq, inv = np.unique(local, return_inverse=True)
            ds = self._dataset(int(k))
            try:
                lo, hi = int(uniq[0]), int(uniq[-1]) + 1
                if hi - lo <= 2 * len(uniq):
                    block = ds[lo:hi][uniq - lo]
                else:
                    block = ds[uniq]
            except (OSError, ValueError) as exc:
                raise DatasetError(f"{self.paths[k]}: cannot read {self.name!r}: {exc}") from exc
            out[sel] = block[inv]
        return out

    def __getitem__(self, item):
        n = len(self)
        if isinstance(item, slice):
            idx = np.arange(n)[item]
        elif isinstance(item, int | np.integer):
            i = int(item)
            if i < -n or i >= n:
                raise IndexError(f"index {i} out of range for {self.name!r} of length {n}")
            return self._decode(self._read(np.array([i % n])))[0]
        else:
            idx = np.asarray(item)
            if idx.dtype == bool:
                idx = np.flatnonzero(idx)
            if idx.ndim != 1 or (idx.size and idx.dtype.kind not in "iu"):
                raise IndexError(f"{self.name!r}: index must be an int, a slice or a 1-D int array")
            idx = idx.astype(np.int64)
            if idx.size and (idx.min() < -n or idx.max() >= n):
                raise IndexError(f"{self.name!r}: index out of range [0, {n})")
            idx = np.where(idx < 0, idx + n, idx)
        return self._decode(self._read(np.asarray(idx, dtype=np.int64)))

    def __array__(self, dtype=None, copy=None):
        a = self[:]
        return a if dtype is None else a.astype(dtype)

    def __repr__(self):
        return f"LazyColumn({self.name!r}, shape={self.shape}, dtype={self.dtype})"


class HandTable:
    """The samples of one hand: a read-only mapping field -> :class:`LazyColumn`.

    ``len(table)`` is the number of samples, ``table.attrs`` the dataset provenance
    plus ``hand``, ``n_dof``, ``n_grids``.
    """

    def __init__(self, hand: str, shards: list[dict], root: Path, cache: _FileCache, attrs: dict):
        self.hand = hand
        self._paths = [str(root / SHARD_DIR / s["file"]) for s in shards]
        self._counts = [int(s["n_samples"]) for s in shards]
        self._cache = cache
        f = cache.get(self._paths[0])
        self._fields = [k for k in FIELDS if k in f] + sorted(k for k in f if k not in FIELDS)
        self._columns: dict[str, LazyColumn] = {}
        self.attrs = dict(attrs)
        self.attrs["hand"] = hand
        if "q" in f:
            self.attrs["n_dof"] = int(f["q"].shape[1])
        for feat in ("sdf", "wedge"):
            if feat in f:
                self.attrs["n_grids"] = int(f[feat].shape[1])

    def keys(self):
        return list(self._fields)

    def __iter__(self):
        return iter(self._fields)

    def __contains__(self, key):
        return key in self._fields

    def __getitem__(self, key) -> LazyColumn:
        if key not in self._fields:
            raise KeyError(
                f"hand {self.hand!r} has no field {key!r} (fields: {', '.join(self._fields)})"
            )
        col = self._columns.get(key)
        if col is None:
            col = self._columns[key] = LazyColumn(key, self._paths, self._counts, self._cache)
        return col

    def items(self):
        return [(k, self[k]) for k in self._fields]

    def values(self):
        return [self[k] for k in self._fields]

    def get(self, key, default=None):
        return self[key] if key in self._fields else default

    def __len__(self):
        return int(sum(self._counts))

    def __repr__(self):
        return f"HandTable({self.hand!r}, n={len(self)}, fields={self._fields})"


class Dataset:
    """A lazily opened dataset directory (see :func:`open_dataset`).

    Attributes: ``root`` (Path), ``manifest`` (dict), ``attrs`` (provenance: config,
    config_hash, seed, version, git_commit, created, ...), ``hands`` (list of names),
    ``shards`` (manifest shard records). ``len(ds)`` is the total number of samples;
    ``ds.hand(name)`` the :class:`HandTable` of one hand.
    """

    def __init__(self, root, manifest: dict):
        self.root = Path(root)
        self.manifest = manifest
        self.attrs = {k: v for k, v in manifest.items() if k != "shards"}
        self.shards = [dict(s, name=name) for name, s in sorted(manifest.get("shards", {}).items())]
        self._cache = _FileCache()
        self.hands = sorted({s["hand"] for s in self.shards}, key=self._hand_order)
        self._tables: dict[str, HandTable] = {}

    def _hand_order(self, name):
        order = [h.get("name") for h in self.attrs.get("config", {}).get("hands", [])]
        return order.index(name) if name in order else len(order)

    def hand(self, name: str | None = None) -> HandTable:
        """The sample table of hand ``name`` (optional when the dataset has one hand)."""
        if name is None:
            if len(self.hands) != 1:
                raise DatasetError(f"{self.root}: dataset has hands {self.hands}; name one")
            name = self.hands[0]
        if name not in self.hands:
            raise DatasetError(
                f"{self.root}: no hand {name!r} in dataset (hands: {', '.join(self.hands)})"
            )
        t = self._tables.get(name)
        if t is None:
            shards = [s for s in self.shards if s["hand"] == name and s["n_samples"] > 0]
            if not shards:
                raise DatasetError(f"{self.root}: hand {name!r} has no samples")
            t = self._tables[name] = HandTable(name, shards, self.root, self._cache, self.attrs)
        return t

    def __len__(self):
        return int(sum(s["n_samples"] for s in self.shards))

    def close(self):
        self._cache.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def verify(self) -> list[str]:
        """Check every shard's existence, size and sha256; return the problems found."""
        return verify_dataset(self.root)

    def __repr__(self):
        return f"Dataset({str(self.root)!r}, hands={self.hands}, n={len(self)})"


def open_dataset(root, *, allow_incomplete: bool = False) -> Dataset:
    """Open a dataset directory lazily (only the manifest is read now).

    Raises :class:`DatasetError` naming the file when the manifest is missing or
    corrupt, a listed shard is missing or has the wrong size, or the dataset is
    incomplete (generation interrupted) unless ``allow_incomplete``. Shard contents are
    read on demand; ``verify_dataset`` checks the checksums.
    """
    root = Path(root)
    m = read_manifest(root)
    if not m.get("complete") and not allow_incomplete:
        done = len(m.get("shards", {}))
        raise DatasetError(
            f"{root}: dataset is incomplete ({done} of {m.get('n_tasks', '?')} shards); "
            "re-run `nearcontact generate` with the same config to finish it"
        )
    for s in m.get("shards", {}).values():
        p = root / SHARD_DIR / s["file"]
        try:
            size = p.stat().st_size
        except OSError:
            raise DatasetError(f"{p}: shard listed in the manifest is missing") from None
        if size != s["bytes"]:
            raise DatasetError(
                f"{p}: shard has {size} bytes, manifest says {s['bytes']} (truncated?)"
            )
    return Dataset(root, m)


def verify_dataset(root) -> list[str]:
    """Problems found checking ``root`` (missing, resized or altered shards); [] if sound."""
    root = Path(root)
    m = read_manifest(root)
    problems = []
    if not m.get("complete"):
        problems.append(
            f"{root}: incomplete ({len(m.get('shards', {}))} of {m.get('n_tasks')} shards)"
        )
    for _name, s in sorted(m.get("shards", {}).items()):
        p = root / SHARD_DIR / s["file"]
        if not p.is_file():
            problems.append(f"{p}: missing")
            continue
        if p.stat().st_size != s["bytes"]:
            problems.append(f"{p}: size {p.stat().st_size} != {s['bytes']} (truncated?)")
            continue
        if sha256_file(p) != s["sha256"]:
            problems.append(f"{p}: sha256 mismatch (corrupt)")
    return problems


# ---------------------------------------------------------------------- torch wrapper


def _torch_dataset_base():
    torch = require_extra("torch", "torch")
    return torch, torch.utils.data.Dataset


class TorchGraspDataset:
    """A torch ``Dataset`` over one hand of a dataset (``[torch]`` extra).

    ``item i -> (x, y)``: ``x`` the feature ``(G, H, W)`` float32 tensor (feature a field
    name, e.g. ``"sdf"``, ``"wedge"``; ``feature=("sdf", "sdf_orientation")`` concatenates
    channels); ``y`` a float32 tensor of the label fields (default
    ``("eps_mean", "eps_var")``; a single name gives a scalar). ``indices`` restricts to
    a subset. Reads lazily, so it works with ``DataLoader(num_workers>0)``.
    """

    def __init__(
        self, dataset, hand=None, feature="sdf", label=("eps_mean", "eps_var"), indices=None
    ):
        self.torch, _ = _torch_dataset_base()
        if isinstance(dataset, str | os.PathLike):
            dataset = open_dataset(dataset)
        self.table = dataset.hand(hand) if isinstance(dataset, Dataset) else dataset
        self.features = (feature,) if isinstance(feature, str) else tuple(feature)
        self.labels = (label,) if isinstance(label, str) else tuple(label)
        self.scalar = isinstance(label, str)
        for f in self.features + self.labels:
            if f not in self.table:
                raise DatasetError(
                    f"dataset has no field {f!r} (fields: {', '.join(self.table.keys())})"
                )
        n = len(self.table)
        self.indices = np.arange(n) if indices is None else np.asarray(indices, dtype=np.int64)

    def __len__(self):
        return len(self.indices)

    def __getitem__(self, i):
        j = int(self.indices[i])
        x = np.concatenate(
            [np.asarray(self.table[f][j], dtype=np.float32) for f in self.features], axis=0
        )
        y = np.array([float(self.table[f][j]) for f in self.labels], dtype=np.float32)
        xt = self.torch.from_numpy(x)
        yt = self.torch.from_numpy(y)
        return xt, (yt[0] if self.scalar else yt)
