"""Snapshot codec: a learner as one msgpack document, restored bit for bit.

Layout (msgpack map)::

    {"format": "dtem.map", "version": 2,
     "header": {"modality", "time", "params", "counts", "remote_modalities"},
     "body": <bin: msgpack map of named arrays and scalars>,
     "crc32": <crc32 of body>}

Arrays in the body are ``{"dtype": str, "shape": [..], "data": <bin>}``
(little-endian). The header can be read without the body
(:func:`read_header`), e.g. to list maps. Only the live part of each array
is stored; capacities are not part of the state, nor are the class blocks,
which are rebuilt from the receptors' classes. Receptors are ``rf`` (rows:
activity, stimulation, trigger time, creation pose x, y, θ) and ``ri`` (rows
in the order of ``graph.SNAPSHOT_RI``), edges ``ef`` and ``ei`` (``graph``'s
``EF_*`` and ``EI_*`` order). Version 2 dropped the class
linked list of version 1 (``RI_NEXT_CLS``, receptor row 9, and ``cls_tab``);
version 1 snapshots are still read. Version 3 adds ``"recognition"`` to the
body where the modality verifies (docs/algorithm.md, change 6): the
keyframes' arrays (receptor ids, creation times, float16 ranges,
descriptors), the receptors' creation times ``born`` and the places being
followed ``track``; versions 1 and 2 load without keyframes (their
parameters have no recognition, so the restored map verifies nothing, as
when it was saved).

Errors: :class:`~.errors.SnapshotVersionError` for another format or
version, :class:`~.errors.CorruptSnapshotError` for truncated or damaged bytes
and for any field :mod:`.snapshot_check` finds out of range (checked before a
kernel reads it: a checksum says the bytes are the ones written, not that a
learner wrote them).
"""

from __future__ import annotations

import zlib
from typing import TYPE_CHECKING, Any

import msgpack
import numpy as np

from . import graph as g
from .clustering import Clusterer
from .errors import CorruptSnapshotError, SnapshotVersionError
from .params import Params
from .recognition import KeyframeStore
from .snapshot_check import check
from .types import SNAPSHOT_FORMAT

if TYPE_CHECKING:
    from .learner import Learner
    from .types import Pose

__all__ = ["FORMAT", "VERSION", "decode", "encode", "read_header"]

FORMAT = SNAPSHOT_FORMAT
VERSION = 3
READABLE = (1, 2, 3)
_V1_RI_NEXT_CLS = 9


def _arr(a: np.ndarray) -> dict[str, Any]:
    a = np.ascontiguousarray(a)
    return {
        "dtype": a.dtype.newbyteorder("<").str,
        "shape": list(a.shape),
        "data": a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes(),
    }


def _unarr(d: Any, name: str) -> np.ndarray:
    try:
        dtype = np.dtype(d["dtype"])
        shape = tuple(int(s) for s in d["shape"])
        if dtype.kind not in "fiu" or dtype.itemsize > 8 or min(shape, default=0) < 0:
            raise ValueError(f"dtype {dtype} or shape {shape} is not a snapshot array's")
        a = np.frombuffer(d["data"], dtype=dtype)
        return a.reshape(shape).astype(dtype.newbyteorder("="))
    except (KeyError, TypeError, ValueError) as exc:
        raise CorruptSnapshotError(f"snapshot array {name!r} is damaged: {exc}") from exc


def encode(lrn: Learner) -> bytes:
    st = lrn._g
    nrec, hwm = st.n_receptors, int(st.gs[g.G_HWM])
    rf, ri = st.receptor_fields(nrec)
    ef, ei = st.edge_fields(hwm)
    arrays: dict[str, np.ndarray] = {
        "rf": np.vstack((rf, _pose_rows(lrn))),
        "ri": ri,
        "ef": ef,
        "ei": ei,
        "gs": st.gs,
        "gf": st.gf,
    }
    for name, a in lrn._clusterer.arrays().items():
        arrays["clu_" + name] = a
    window = lrn._pre.state()
    arrays["pre_window"] = np.array(window) if window else np.zeros((0, 0))
    state: dict[str, Any] = {}
    rec = lrn._recognizer
    if rec is not None:
        kf = rec.keyframes.arrays() if rec.keyframes is not None else None
        state["recognition"] = {
            "keyframes": None if kf is None else {k: _arr(v) for k, v in kf.items()},
            "beams": None if rec.keyframes is None else rec.keyframes.beams,
            "born": _arr(rec.born),
            "track": list(rec.track),
        }
    body = msgpack.packb(
        {
            **state,
            "arrays": {k: _arr(v) for k, v in arrays.items()},
            "remote_index": lrn._remote_index,
            "sample_dim": lrn.sample_dim,
            "clusterer_dim": lrn._clusterer.dim,
            "last_time": lrn.last_time,
            "samples": lrn.samples,
        },
        use_bin_type=True,
    )
    header = {
        "modality": lrn.modality,
        "time": lrn.last_time,
        "params": lrn.params.model_dump(mode="json"),
        "counts": lrn.stats(),
        "remote_modalities": lrn.remote_modalities,
    }
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "header": header,
        "body": body,
        "crc32": zlib.crc32(body),
    }
    return msgpack.packb(doc, use_bin_type=True)  # type: ignore[no-any-return]


def _outer(data: bytes) -> dict[str, Any]:
    if not isinstance(data, bytes | bytearray | memoryview):
        raise CorruptSnapshotError(f"snapshot must be bytes, got {type(data).__name__}")
    try:
        doc = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types
        raise CorruptSnapshotError(f"snapshot is truncated or not msgpack: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise SnapshotVersionError(f"not a dtem map snapshot (format {got!r})")
    if doc.get("version") not in READABLE:
        raise SnapshotVersionError(
            f"snapshot version {doc.get('version')!r} is not readable by this build "
            f"(reads versions {', '.join(map(str, READABLE))})"
        )
    if not isinstance(doc.get("header"), dict) or not isinstance(doc.get("body"), bytes):
        raise CorruptSnapshotError("snapshot lacks its header or body")
    return doc


def read_header(data: bytes) -> dict[str, Any]:
    """The snapshot's header (modality, time, params, counts) without its arrays."""
    return dict(_outer(data)["header"])


def decode(data: bytes) -> Learner:
    from .learner import Learner

    doc = _outer(data)
    body = doc["body"]
    if zlib.crc32(body) != doc.get("crc32"):
        raise CorruptSnapshotError("snapshot checksum mismatch: the map is damaged")
    header = doc["header"]
    try:
        params = Params.model_validate(header["params"])
        state = msgpack.unpackb(body, raw=False, strict_map_key=False)
        arrays = {k: _unarr(v, k) for k, v in state["arrays"].items()}
        if doc["version"] == 1:
            arrays["ri"] = np.delete(arrays["ri"], _V1_RI_NEXT_CLS, axis=0)
        check(arrays, state, params, str(header["modality"]), doc["version"])
        lrn = Learner(params, modality=str(header["modality"]))
        st = lrn._g
        nrec = arrays["rf"].shape[1]
        hwm = arrays["ef"].shape[1]
        st.gs = arrays["gs"].astype(np.int64)
        st.gf = arrays["gf"].astype(np.float64)
        rf, nf = arrays["rf"], len(g.SNAPSHOT_RF)
        if rf.shape[0] != nf + 3:  # the fields, then the creation pose
            raise CorruptSnapshotError("snapshot receptor arrays have the wrong shape")
        st.set_receptors(rf[:nf], arrays["ri"], g._doubled(64, max(nrec, 1)))
        st.set_edges(arrays["ef"], arrays["ei"], g._doubled(128, max(hwm, 1)))
        poses = rf[nf:]
        # blocks of caps 4, 8, ... take at most 4 slots per receptor
        st.members = np.full(g._doubled(256, 4 * nrec + 64), -1, dtype=np.int64)
        st.ensure(max_cls=int(st.ri[g.RI_CLS, :nrec].max(initial=0)))
        used = g.rebuild_members(st.ri, nrec, st.cls_tab, st.members)
        if doc["version"] == 1:
            st.gs[g.G_MEMBERS] = used  # unused slot in version 1
        elif used != int(st.gs[g.G_MEMBERS]):
            raise CorruptSnapshotError("snapshot classes do not match its counts")
        if (
            st.gs.size != int(st.pi[g.PI_OFF_BUNDLE_N]) + params.max_modalities
            or st.gf.size != g.NGF
        ):
            raise CorruptSnapshotError("snapshot state does not match its parameters")
        if int(st.gs[g.G_NREC]) != nrec or int(st.gs[g.G_HWM]) != hwm:
            raise CorruptSnapshotError("snapshot counts do not match its arrays")
        st.rebuild_late()  # derived, not saved
        clu = {k[4:]: v for k, v in arrays.items() if k.startswith("clu_")}
        lrn._clusterer = Clusterer.from_arrays(
            params.modality(lrn.modality).clustering, state["clusterer_dim"], clu
        )
        window = arrays["pre_window"]
        lrn._pre.restore(list(window) if window.size else [])
        lrn._remote_index = {str(k): int(v) for k, v in state["remote_index"].items()}
        lrn.sample_dim = state["sample_dim"]
        lrn.last_time = state["last_time"]
        lrn.samples = int(state["samples"])
        _restore_recognition(lrn, state.get("recognition"))
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        if isinstance(exc, CorruptSnapshotError | SnapshotVersionError):
            raise
        raise CorruptSnapshotError(f"snapshot content is damaged: {exc}") from exc
    _index(lrn, poses)
    return lrn


def _restore_recognition(lrn: Learner, saved: Any) -> None:
    """Keyframes and tracking state of a version-3 body (absent before)."""
    rec = lrn._recognizer
    if saved is None or rec is None:
        return  # an older map, or one whose modality verifies nothing
    if not isinstance(saved, dict):
        raise CorruptSnapshotError("snapshot recognition state is damaged")
    born = _unarr(saved["born"], "born")
    track = saved["track"]
    nlocal = int(lrn._g.gs[g.G_NLOCAL])
    if born.ndim != 1 or born.dtype != np.float64:
        raise CorruptSnapshotError("snapshot receptor creation times are damaged")
    if not isinstance(track, list) or not all(
        isinstance(r, int) and 0 <= r < nlocal for r in track
    ):
        raise CorruptSnapshotError("snapshot tracked places are not receptors of the map")
    rec.born, rec.track = born, list(track)
    if saved["keyframes"] is not None:
        kf = {k: _unarr(v, f"keyframes.{k}") for k, v in saved["keyframes"].items()}
        if kf["receptor"].size and int(kf["receptor"].max()) >= nlocal:
            raise CorruptSnapshotError("snapshot keyframes name receptors the map lacks")
        rec.keyframes = KeyframeStore.from_arrays(int(saved["beams"]), rec.p.max_keyframes, kf)


def _index(lrn: Learner, poses: np.ndarray) -> None:
    """Rebuild the Python-side indexes (mirrors, creation poses) from the arrays."""
    st = lrn._g
    n = st.n_receptors
    mod, ids = st.ri[g.RI_MOD, :n], st.ri[g.RI_ID, :n]
    mirrors = np.flatnonzero(mod >= 0)
    lrn._mirror_of = dict(
        zip(
            zip(mod[mirrors].tolist(), ids[mirrors].tolist(), strict=True),
            mirrors.tolist(),
            strict=True,
        )
    )
    lrn._local_at = np.flatnonzero(mod < 0).tolist()  # ids are dense, in order
    rec_pose: list[Pose | None] = [None] * n
    with_pose = np.flatnonzero((st.ri[g.RI_HASPOSE, :n] == 1) & (mod < 0))
    for i, p in zip(with_pose.tolist(), poses[:, with_pose].T.tolist(), strict=True):
        rec_pose[i] = (p[0], p[1], p[2])
    lrn._rec_pose = rec_pose


def _pose_rows(lrn: Learner) -> np.ndarray:
    """Creation poses as the format's three receptor rows (0 where none)."""
    st, n = lrn._g, lrn._g.n_receptors
    rows = np.zeros((n, 3))
    with_pose = np.flatnonzero(st.ri[g.RI_HASPOSE, :n] == 1).tolist()
    if with_pose:
        rows[with_pose] = [lrn._rec_pose[i] for i in with_pose]
    return rows.T
