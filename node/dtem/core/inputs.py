"""Validation of everything a learner takes in; shared by both learners.

Each check raises an :class:`~dtem.core.errors.InputError` subclass before
any state is touched, so a rejected input leaves the learner unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .errors import InvalidRemoteError, InvalidSampleError, TimeOrderError
from .types import Hypothesis, Pose, RemoteHypothesis

__all__ = [
    "MAX_CLASS",
    "check_event",
    "check_events",
    "check_pose",
    "check_remote",
    "check_time",
]

MAX_CLASS = (1 << 24) - 1
"""Largest event class a learner takes (classes index a dense table)."""

MAX_REMOTE_ENTRIES = 64

MAX_REMOTE_ID = (1 << 31) - 1
"""Largest remote receptor or sequence id: a mirror keeps both in int32 fields."""


def check_time(t: object, last: float | None) -> float:
    try:
        tf = float(t)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InvalidSampleError(f"time is not a number: {t!r}") from exc
    if not math.isfinite(tf):
        raise InvalidSampleError(f"time must be finite, got {tf}")
    if last is not None and tf < last:
        raise TimeOrderError(f"time went backwards: {tf!r} after {last!r}")
    return tf


def check_pose(pose: object) -> Pose | None:
    if pose is None:
        return None
    if type(pose) is tuple and len(pose) == 3:  # the common case, checked in one go
        x, y, th = pose
        if (
            type(x) is float
            and type(y) is float
            and type(th) is float
            and math.isfinite(x + y + th)
        ):
            return (x, y, th)
    try:
        x, y, th = (float(v) for v in pose)  # type: ignore[attr-defined]
    except (TypeError, ValueError) as exc:
        raise InvalidSampleError(f"pose must be (x, y, theta), got {pose!r}") from exc
    if not all(math.isfinite(v) for v in (x, y, th)):
        raise InvalidSampleError(f"pose must be finite, got {pose!r}")
    return (x, y, th)


def check_event(
    t: object, cls: object, similarity: object, pose: object, last: float | None
) -> tuple[float, int, float, Pose | None]:
    if (  # the common case, plain floats and an int, in one test
        type(t) is float
        and type(cls) is int
        and type(similarity) is float
        and pose is None
        and math.isfinite(t)
        and (last is None or t >= last)
        and 0 <= cls <= MAX_CLASS
        and 0.0 <= similarity <= 1.0
    ):
        return t, cls, similarity, None
    tf = check_time(t, last)
    if isinstance(cls, bool) or not isinstance(cls, int):
        try:
            k = int(cls)  # type: ignore[call-overload]
        except (TypeError, ValueError) as exc:
            raise InvalidSampleError(f"event class must be an integer, got {cls!r}") from exc
        if k != cls:
            raise InvalidSampleError(f"event class must be an integer, got {cls!r}")
    else:
        k = cls
    if not 0 <= k <= MAX_CLASS:
        raise InvalidSampleError(f"event class must be in [0, {MAX_CLASS}], got {k}")
    try:
        s = float(similarity)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InvalidSampleError(f"similarity is not a number: {similarity!r}") from exc
    if not 0.0 <= s <= 1.0:
        raise InvalidSampleError(f"similarity must be in [0, 1], got {s}")
    return tf, k, s, check_pose(pose)


def check_events(
    t: object, cls: object, similarity: object, pose: object, last: float | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[Pose | None], np.ndarray]:
    """A batch of events, checked whole: ``t``, ``cls``, ``similarity`` as
    arrays of shape ``(n,)`` (float64, int64, float64), the poses (None, or
    one for every event), and ``has`` (int64 ``(n,)``: 1 where a pose is
    given). An empty batch comes back empty, unchecked beyond its lengths."""
    ts = np.ascontiguousarray(t, dtype=np.float64).reshape(-1)
    n = ts.size
    try:
        ks_raw = np.asarray(cls)
        ks = ks_raw.astype(np.int64).reshape(-1)
        ss = np.ascontiguousarray(similarity, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidSampleError(f"events are not numeric: {exc}") from exc
    if ks.size != n or ss.size != n:
        raise InvalidSampleError(f"t, cls, similarity differ in length: {n}, {ks.size}, {ss.size}")
    if n == 0:
        return ts, ks, ss, [], np.zeros(0, dtype=np.int64)
    if not np.all(np.isfinite(ts)):
        raise InvalidSampleError("event times must be finite")
    prev = ts[0] if last is None else last
    if ts[0] < prev or np.any(np.diff(ts) < 0):
        raise TimeOrderError("event times must not go backwards")
    if not np.array_equal(ks, ks_raw.reshape(-1)) or ks.min() < 0 or ks.max() > MAX_CLASS:
        raise InvalidSampleError(f"event classes must be integers in [0, {MAX_CLASS}]")
    if not np.all((ss >= 0.0) & (ss <= 1.0)):
        raise InvalidSampleError("similarities must be in [0, 1]")
    if pose is None:
        poses: list[Pose | None] = [None] * n
        has = np.zeros(n, dtype=np.int64)
    else:
        pa = np.ascontiguousarray(pose, dtype=np.float64)
        if pa.shape != (n, 3) or not np.all(np.isfinite(pa)):
            raise InvalidSampleError(f"poses must be finite with shape ({n}, 3)")
        poses = [(a, b, c) for a, b, c in pa.tolist()]
        has = np.ones(n, dtype=np.int64)
    return ts, ks, ss, poses, has


def check_remote(
    modality: object,
    own: str,
    hypotheses: Sequence[RemoteHypothesis | Hypothesis],
    t: object,
    last: float | None,
) -> tuple[list[RemoteHypothesis], float]:
    if not isinstance(modality, str) or not modality:
        raise InvalidRemoteError(f"remote modality must be a non-empty string, got {modality!r}")
    if modality == own:
        raise InvalidRemoteError(f"an activity list of this learner's own modality {own!r}")
    if t is None:
        tf = last if last is not None else 0.0
    else:
        try:
            tf = float(t)  # type: ignore[arg-type]
        except (TypeError, ValueError) as exc:
            raise InvalidRemoteError(f"remote time is not a number: {t!r}") from exc
        if not math.isfinite(tf):
            raise InvalidRemoteError(f"remote time must be finite, got {tf}")
    if len(hypotheses) > MAX_REMOTE_ENTRIES:
        raise InvalidRemoteError(
            f"remote list has {len(hypotheses)} entries, at most {MAX_REMOTE_ENTRIES}"
        )
    out: list[RemoteHypothesis] = []
    seen: set[int] = set()
    for h in hypotheses:
        try:
            rid, seq, act = int(h.id), int(h.seq_id), float(h.activity)
            sensors = int(h.sensors)
        except (AttributeError, TypeError, ValueError) as exc:
            raise InvalidRemoteError(f"malformed remote hypothesis {h!r}: {exc}") from exc
        if rid < 0 or rid in seen:
            raise InvalidRemoteError(f"remote receptor id {rid} is negative or repeated")
        if rid > MAX_REMOTE_ID or not -MAX_REMOTE_ID - 1 <= seq <= MAX_REMOTE_ID:
            raise InvalidRemoteError(
                f"remote receptor {rid} (sequence {seq}): ids above {MAX_REMOTE_ID} are not taken"
            )
        if not (math.isfinite(act) and 0.0 <= act <= 1.0):
            raise InvalidRemoteError(f"remote activity must be in [0, 1], got {act}")
        if sensors < 1:
            raise InvalidRemoteError(f"remote sensors must be >= 1, got {sensors}")
        seen.add(rid)
        if act > 0.0:  # a candidate outside the sender's wave (change 6) mirrors nothing
            out.append(RemoteHypothesis(rid, seq, act, sensors))
    return out, tf
