"""One exception hierarchy for nearcontact.

Every error the library raises on bad input derives from :class:`NearContactError`,
so callers can catch the whole family at once. Each subclass names a domain; the
message always names the offending element (file, link, joint, field, shape).

Warnings derive from :class:`NearContactWarning`.
"""

from __future__ import annotations


class NearContactError(Exception):
    """Root of every error raised by nearcontact."""


class InputShapeError(NearContactError, ValueError):
    """An array argument has the wrong shape, dtype or non-finite values."""


class InvalidMeshError(NearContactError):
    """A mesh file or mesh object cannot be used (empty, garbage, NaN, open, ...)."""


class MeshScaleError(InvalidMeshError):
    """A mesh's size is implausible for metres and no ``scale=`` was given to fix it."""


class SDFError(NearContactError):
    """A signed distance field cannot be built, queried or loaded."""


class SDFFileError(SDFError):
    """An SDF file is corrupted, truncated or from an incompatible version."""


class RayCastError(NearContactError):
    """A ray-casting backend is unavailable or was given bad rays."""


class HandModelError(NearContactError):
    """A hand model is malformed (XML, missing mesh, joint limits, kinematic cycle, ...).

    ``problems`` holds every problem found, when a loader collected several.
    """

    def __init__(self, message: str, problems: list[str] | None = None):
        self.problems = list(problems or [])
        if self.problems:
            message = message + "\n  - " + "\n  - ".join(self.problems)
        super().__init__(message)


class GridSpecError(HandModelError):
    """A grid specification is invalid (unknown link, bad tangents, bad resolution, ...)."""


class ConfigurationError(NearContactError, ValueError):
    """A joint configuration or pose is invalid (wrong length, NaN, out of limits)."""


class GraspError(NearContactError):
    """Grasp simulation or quality evaluation was given unusable input."""


class ConfigError(NearContactError):
    """A dataset / training configuration file is invalid; the message names the field."""


class DatasetError(NearContactError):
    """A dataset directory is unreadable, corrupted or belongs to another config."""


class CheckpointError(NearContactError):
    """A model checkpoint is incompatible, tampered with or unreadable."""


class MissingExtraError(NearContactError, ImportError):
    """An optional dependency is not installed; the message names the pip extra."""


class NearContactWarning(UserWarning):
    """Root of every warning emitted by nearcontact."""


class MeshRepairWarning(NearContactWarning):
    """A mesh was repaired on load; the message lists what was changed."""


class MeshScaleWarning(NearContactWarning):
    """A mesh looks like it is not in metres (e.g. millimetres)."""


class VolumeGrowWarning(NearContactWarning):
    """The SDF volume was grown to fit an object larger than requested."""


class JointLimitWarning(NearContactWarning):
    """Joint values outside their limits were clipped."""


def require_extra(module: str, extra: str):
    """Import ``module`` lazily; raise :class:`MissingExtraError` naming the pip extra.

    >>> torch = require_extra("torch", "torch")  # doctest: +SKIP
    """
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise MissingExtraError(
            f"'{module}' is required for this feature but is not installed; "
            f"install it with: pip install 'nearcontact[{extra}]'"
        ) from exc
