"""The numba cache guard: a change of any source file drops the package's cached kernels."""

from __future__ import annotations

import os

from nearcontact._numbacache import STAMP, guard


def _tree(tmp_path):
    root = tmp_path / "pkg"
    (root / "sub" / "__pycache__").mkdir(parents=True)
    (root / "a.py").write_text("x = 1\n")
    (root / "sub" / "b.py").write_text("y = 2\n")
    cached = [
        root / "sub" / "__pycache__" / "b.kernel-3.py311.nbi",
        root / "sub" / "__pycache__" / "b.kernel-3.py311.0.nbc",
    ]
    for f in cached:
        f.write_bytes(b"\0")
    keep = root / "sub" / "__pycache__" / "b.cpython-311.pyc"
    keep.write_bytes(b"\0")
    return root, cached, keep


def test_guard_drops_kernels_when_a_source_changes(tmp_path, monkeypatch):
    monkeypatch.delenv("NEARCONTACT_NO_CACHE_GUARD", raising=False)
    root, cached, keep = _tree(tmp_path)
    assert guard(root) == 2  # no stamp yet: the cache cannot be trusted
    assert not any(f.exists() for f in cached) and keep.exists()
    assert (root / "__pycache__" / STAMP).is_file()
    for f in cached:  # numba writes its kernels again
        f.write_bytes(b"\0")
    assert guard(root) == 0  # same sources: the cache stays
    assert all(f.exists() for f in cached)
    # another module than the kernel's own changes (a callee): the cache goes
    a = root / "a.py"
    a.write_text("x = 10\n")
    os.utime(a, ns=(a.stat().st_atime_ns, a.stat().st_mtime_ns + 1_000_000))
    assert guard(root) == 2
    assert not any(f.exists() for f in cached)


def test_guard_can_be_turned_off(tmp_path, monkeypatch):
    root, cached, _ = _tree(tmp_path)
    monkeypatch.setenv("NEARCONTACT_NO_CACHE_GUARD", "1")
    assert guard(root) == 0
    assert all(f.exists() for f in cached)
