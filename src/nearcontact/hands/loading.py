"""``load_hand``: one entry point for built-in hands, URDF and MJCF files.

Built-in hands (see :mod:`nearcontact.hands.library`): ``barrett``, ``pr2``, ``shadow``.
Files: ``.urdf`` -> :func:`nearcontact.hands.urdf.load_urdf`; ``.xml`` / ``.mjcf`` ->
:func:`nearcontact.hands.mjcf.load_mjcf` (both imported only when used).

Loaded models keep their root link frame as the hand frame (``T_hand_root`` identity)
unless the loader knows better; give them the hand-frame convention (origin at the palm
centre, ``+z`` out of the palm) with :meth:`HandModel.with_hand_frame`.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from ..errors import HandModelError
from .model import HandModel

#: built-in hand name -> module under nearcontact.hands.library providing ``build(grids)``
_BUILTINS = {
    "barrett": "nearcontact.hands.library.barrett",
    "pr2": "nearcontact.hands.library.pr2",
    "shadow": "nearcontact.hands.library.shadow",
}
_CACHE: dict[str, HandModel] = {}


def hand_names() -> list[str]:
    """Names of the built-in hands."""
    return sorted(_BUILTINS)


def builtin_grid_spec(name: str) -> Path:
    """Path of the grid spec TOML shipped with built-in hand ``name``."""
    if name not in _BUILTINS:
        raise HandModelError(
            f"unknown built-in hand '{name}' (built-ins: {', '.join(hand_names())})"
        )
    return Path(__file__).parent / "library" / f"{name}_grids.toml"


def load_hand(name_or_path, grids=None) -> HandModel:
    """Load a hand.

    Parameters
    ----------
    name_or_path : str or Path
        A built-in name (:func:`hand_names`) or a ``.urdf`` / ``.xml`` / ``.mjcf`` file.
    grids : GridSpec, str, Path or list of dict, optional
        Grid spec; for a built-in it replaces the shipped spec.

    Returns
    -------
    HandModel
        Built-in models without ``grids`` are built once per process and shared (models are
        immutable).

    Raises
    ------
    HandModelError
        Unknown name (listing the built-ins), missing file, unknown extension, or whatever
        the loader reports.
    """
    key = str(name_or_path)
    if key in _BUILTINS and not Path(key).suffix:
        if grids is None:
            if key not in _CACHE:
                _CACHE[key] = importlib.import_module(_BUILTINS[key]).build()
            return _CACHE[key]
        return importlib.import_module(_BUILTINS[key]).build(grids=grids)
    path = Path(key)
    suffix = path.suffix.lower()
    if suffix not in (".urdf", ".xml", ".mjcf"):
        raise HandModelError(
            f"unknown hand '{key}': not a built-in (built-ins: {', '.join(hand_names())}) "
            "and not a .urdf, .xml or .mjcf file"
        )
    if not path.is_file():
        raise HandModelError(f"hand file '{path}' does not exist")
    if suffix == ".urdf":
        from .urdf import load_urdf

        return load_urdf(path, grids=grids)
    from .mjcf import load_mjcf

    return load_mjcf(path, grids=grids)
