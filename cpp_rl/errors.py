"""User-facing errors.

Every error a user can cause (a missing file, a mesh that is not a disk, an unknown object or
config key) is raised as a :class:`CppRLError` whose message is one line that names the problem
and the fix. The command-line entry points print that line and exit non-zero, without a traceback.
"""

from __future__ import annotations


class CppRLError(Exception):
    """An error caused by the user's input; ``str(err)`` is one line: the problem and the fix."""

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


class DataMissingError(CppRLError):
    """A data file (e.g. a SPONGE mesh) is not where it is expected."""


class MeshError(CppRLError):
    """A mesh file cannot be read or holds invalid geometry."""


class ROIError(CppRLError):
    """The region of interest is empty, closed, non-manifold or not a disk."""


class ConfigError(CppRLError):
    """A configuration value or key is invalid."""
