"""Typed exceptions of the learner.

Hierarchy::

    DtemError                    base of everything dtem raises on purpose
    ├── ParamsError              a parameter file or value is invalid
    ├── InputError               a sample, event or remote list is rejected;
    │   │                        the learner's state is unchanged
    │   ├── InvalidSampleError   NaN/inf values, wrong dimension or dtype
    │   ├── TimeOrderError       time went backwards
    │   └── InvalidRemoteError   a remote activity list is malformed
    └── SnapshotError            a snapshot cannot be read
        ├── SnapshotVersionError an unknown format or version
        └── CorruptSnapshotError truncated or damaged bytes

Each carries a message meant for a person: what was wrong and with which value.
"""

from __future__ import annotations

__all__ = [
    "CorruptSnapshotError",
    "DtemError",
    "InputError",
    "InvalidRemoteError",
    "InvalidSampleError",
    "ParamsError",
    "SnapshotError",
    "SnapshotVersionError",
    "TimeOrderError",
]


class DtemError(Exception):
    """Base of every exception dtem raises on purpose."""


class ParamsError(DtemError, ValueError):
    """A parameter file or value is invalid."""


class InputError(DtemError, ValueError):
    """An input was rejected; the learner's state is unchanged."""

    #: short machine-readable reason, used to count rejections in node status
    reason: str = "invalid_input"


class InvalidSampleError(InputError):
    reason = "invalid_sample"


class TimeOrderError(InputError):
    reason = "time_backwards"


class InvalidRemoteError(InputError):
    reason = "invalid_remote"


class SnapshotError(DtemError, ValueError):
    """A snapshot cannot be read."""


class SnapshotVersionError(SnapshotError):
    """The snapshot's format or version is not one this build reads."""


class CorruptSnapshotError(SnapshotError):
    """The snapshot's bytes are truncated or damaged."""
