"""Numba's on-disk kernel cache, kept in step with the source of the whole package.

Kernels are compiled with ``@njit(cache=True)``: numba stores them next to their source
in ``__pycache__`` (``*.nbi`` index, ``*.nbc`` code) and reuses them while *the file that
defines the kernel* keeps its timestamp and size. It does not look at the files of the
kernels it calls. A kernel whose callee in another module changed (``advance.close_kernel``
calling ``bounds.link_step``, say, after a ``git pull`` or an edit of ``bounds.py`` alone)
is loaded from the cache and runs the *old* callee: wrong numbers, silently.

:func:`guard` closes that gap. At ``import nearcontact`` it hashes the package's ``.py``
files (names, sizes and modification times: a few milliseconds) and compares the hash with
the one stored beside the cache (``__pycache__/numba-source-stamp``); when they differ it
deletes every ``*.nbi`` / ``*.nbc`` of the package, so each kernel compiles once more, and
stores the new hash. Where the package directory is not writable (numba then caches
elsewhere, see ``NUMBA_CACHE_DIR``) it does nothing; set ``NUMBA_CACHE_DIR`` to a fresh
directory after upgrading such an install. ``NEARCONTACT_NO_CACHE_GUARD=1`` turns it off.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

STAMP = "numba-source-stamp"


def source_stamp(root: Path) -> str:
    """Hash of the relative path, size and modification time of every ``.py`` file under
    ``root`` (sorted)."""
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        st = p.stat()
        h.update(f"{p.relative_to(root).as_posix()}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def guard(root: Path | str | None = None) -> int:
    """Drop the numba cache under ``root`` (default: this package) when its sources changed
    since the cache was stamped; returns the number of cache files removed (0 when the
    stamp matches, the guard is off, or the directory is not writable)."""
    if os.environ.get("NEARCONTACT_NO_CACHE_GUARD"):
        return 0
    root = Path(root) if root is not None else Path(__file__).resolve().parent
    stamp_file = root / "__pycache__" / STAMP
    try:
        stamp = source_stamp(root)
        if stamp_file.is_file() and stamp_file.read_text().strip() == stamp:
            return 0
        removed = 0
        for pattern in ("*.nbi", "*.nbc"):
            for f in root.rglob(pattern):
                if f.parent.name == "__pycache__":
                    f.unlink(missing_ok=True)
                    removed += 1
        stamp_file.parent.mkdir(exist_ok=True)
        tmp = stamp_file.with_name(f"{STAMP}.{os.getpid()}.tmp")
        tmp.write_text(stamp + "\n")
        os.replace(tmp, stamp_file)
    except OSError as exc:  # read-only install, a race with another process: harmless
        _log().debug("numba cache guard skipped: %s", exc)
        return 0
    if removed:
        _log().info("sources changed since the numba cache was written: %d files removed", removed)
    return removed


def _log():
    import logging  # here, not at import: ``import nearcontact`` stays fast

    return logging.getLogger(__name__)
