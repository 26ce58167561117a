"""Between a learner's parts and the arrays of its :class:`~.state.LearnerState`.

:meth:`~.learner.Learner.state` lays its graph store, clusterer and
preprocessor out as the state's arrays (:func:`state_arrays`, in the
snapshot's order); :meth:`~.learner.Learner.from_state` builds them back
and rebuilds what the learner keeps beside the graph store
(:func:`receptor_indexes`): the record of each mirror (``mirror_of``), the
storage index of each local receptor id (``local_at``) and the creation
pose of each record (``rec_pose``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from . import graph as g
from .clustering import Clusterer
from .preprocess import Preprocessor
from .state import LearnerState
from .types import Pose

__all__ = ["clusterer_of", "pose_rows", "receptor_indexes", "state_arrays", "window_of"]


def state_arrays(
    store: g.GraphStore,
    rec_pose: Sequence[Pose | None],
    clusterer: Clusterer,
    pre: Preprocessor,
) -> dict[str, np.ndarray]:
    """The named arrays of a :class:`~.state.LearnerState` (see :mod:`.state`);
    the graph's share memory with ``store``."""
    nrec, hwm = store.n_receptors, int(store.gs[g.G_HWM])
    rf, ri = store.receptor_fields(nrec)
    ef, ei = store.edge_fields(hwm)
    arrays: dict[str, np.ndarray] = {
        "rf": np.vstack((rf, pose_rows(store, rec_pose))),
        "ri": ri,
        "ef": ef,
        "ei": ei,
        "gs": store.gs,
        "gf": store.gf,
    }
    for name, a in clusterer.arrays().items():
        arrays["clu_" + name] = a
    window = pre.state()
    arrays["pre_window"] = np.array(window) if window else np.zeros((0, 0))
    return arrays


def pose_rows(store: g.GraphStore, rec_pose: Sequence[Pose | None]) -> np.ndarray:
    """Creation poses as the snapshot's three receptor rows (0 where none),
    float64 ``(3, n_receptors)``."""
    n = store.n_receptors
    rows = np.zeros((n, 3))
    with_pose = np.flatnonzero(store.ri[g.RI_HASPOSE, :n] == 1).tolist()
    if with_pose:
        rows[with_pose] = [rec_pose[i] for i in with_pose]
    return rows.T


def clusterer_of(state: LearnerState) -> Clusterer:
    """The clusterer saved in ``state``'s ``clu_*`` arrays."""
    clu = {k[4:]: v for k, v in state.arrays.items() if k.startswith("clu_")}
    return Clusterer.from_arrays(
        state.params.modality(state.modality).clustering, state.clusterer_dim, clu
    )


def window_of(state: LearnerState) -> list[np.ndarray]:
    """The preprocessor's window saved in ``state``, oldest first."""
    window = state.arrays["pre_window"]
    return list(window) if window.size else []


def receptor_indexes(
    store: g.GraphStore, poses: np.ndarray
) -> tuple[dict[tuple[int, int], int], list[int], list[Pose | None]]:
    """The Python-side indexes of a restored ``store``: ``mirror_of``
    ((remote modality, remote id) -> storage index), ``local_at`` (local id
    -> storage index) and ``rec_pose`` (creation pose by storage index),
    from ``poses``, the state's three pose rows (float64 ``(3, n)``)."""
    n = store.n_receptors
    mod, ids = store.ri[g.RI_MOD, :n], store.ri[g.RI_ID, :n]
    mirrors = np.flatnonzero(mod >= 0)
    mirror_of = dict(
        zip(
            zip(mod[mirrors].tolist(), ids[mirrors].tolist(), strict=True),
            mirrors.tolist(),
            strict=True,
        )
    )
    local_at = np.flatnonzero(mod < 0).tolist()  # ids are dense, in order
    rec_pose: list[Pose | None] = [None] * n
    with_pose = np.flatnonzero((store.ri[g.RI_HASPOSE, :n] == 1) & (mod < 0))
    for i, p in zip(with_pose.tolist(), poses[:, with_pose].T.tolist(), strict=True):
        rec_pose[i] = (p[0], p[1], p[2])
    return mirror_of, local_at, rec_pose
