"""The pure, deterministic learner of one mapper node (ALGORITHM.md).

Nothing here touches the network or the clock: time is the timestamp carried
by each input. Exceptions are listed in :mod:`dtem.core.errors`.
"""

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
from .learner import Learner
from .params import ClusteringParams, ModalityParams, Params, PreprocessParams
from .types import Hypothesis, Pose, Prediction, RemoteHypothesis, Update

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
