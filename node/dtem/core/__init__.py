"""The pure, deterministic learner of one mapper node (ALGORITHM.md).

Nothing here touches the network or the clock: time is the timestamp carried
by each input. Exceptions are listed in :mod:`dtem.core.errors`.

The names below load on first use (PEP 562): ``from dtem.core.errors import
DtemError`` must not compile numba kernels, so that ``dtem --help`` answers at
once.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .errors import (
    CorruptSnapshotError,
    DtemError,
    InputError,
    InvalidRemoteError,
    InvalidSampleError,
    ParamsError,
    SnapshotError,
    SnapshotVersionError,
    TimeOrderError,
)

if TYPE_CHECKING:
    from .learner import Learner
    from .params import ClusteringParams, ModalityParams, Params, PreprocessParams
    from .types import Hypothesis, Pose, Prediction, RemoteHypothesis, Update

_LAZY = {
    "Learner": ".learner",
    "ClusteringParams": ".params",
    "ModalityParams": ".params",
    "Params": ".params",
    "PreprocessParams": ".params",
    "Hypothesis": ".types",
    "Pose": ".types",
    "Prediction": ".types",
    "RemoteHypothesis": ".types",
    "Update": ".types",
}

__all__ = [
    "ClusteringParams",
    "CorruptSnapshotError",
    "DtemError",
    "Hypothesis",
    "InputError",
    "InvalidRemoteError",
    "InvalidSampleError",
    "Learner",
    "ModalityParams",
    "Params",
    "ParamsError",
    "Pose",
    "Prediction",
    "PreprocessParams",
    "RemoteHypothesis",
    "SnapshotError",
    "SnapshotVersionError",
    "TimeOrderError",
    "Update",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value  # once loaded, a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
