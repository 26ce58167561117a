"""ROS bags as logs: ``sensor_msgs/msg/LaserScan`` messages as :class:`~dtem.tools.logs.Scan`.

Read with `rosbags <https://gitlab.com/ternaris/rosbags>`_ (pure Python, no ROS
installed), which reads every bag a ROS robot writes:

- **rosbag2** — a directory with ``metadata.yaml`` and ``.mcap`` or sqlite3
  ``.db3`` files (what ``ros2 bag record`` writes), or one of its files; a
  lone ``.mcap`` or ``.db3`` file without ``metadata.yaml`` is read too.
- **ROS 1** — a ``.bag`` file (version 2.0).

Bags are recognised by their content (``metadata.yaml``, the MCAP, SQLite or
``#ROSBAG V2.0`` magic bytes), like the other logs.

Scans (``--scan-topic``; default: the bag's only LaserScan topic):

- ``t`` is the message's ``header.stamp`` (the bag's receive time where the
  stamp is zero), clamped to be non-decreasing as the other readers do.
- Bearings follow the CARMEN convention of :mod:`dtem.tools.logs`: first beam
  rightmost, counter-clockwise; a scan with a negative ``angle_increment`` is
  reversed. ``angle_max`` is ``angle_min + (n - 1) * angle_increment`` (the
  field itself is often off by one beam in drivers).
- Ranges follow REP 117: ``+inf`` (no echo within range) and readings above
  ``range_max`` become ``range_max``, as CARMEN logs write "no return";
  ``-inf`` (too close) becomes ``range_min``; ``NaN`` and readings below
  ``range_min`` (invalid; many drivers write 0) become ``range_max``. A scan
  keeps its beam count, whatever it is; ``max_range`` is ``range_max``.

Poses (``--odom-topic``; default: the only ``nav_msgs/msg/Odometry`` topic,
else ``/tf`` if there is one, else none) are for evaluation and display only,
never for mapping: each scan gets the pose interpolated at its time (linear in
x, y, shortest way in θ; held for at most :data:`POSE_HOLD` seconds beyond the
first and last pose, otherwise ``None``). From ``Odometry``: the pose of
``child_frame_id`` in ``header.frame_id``; from ``/tf``: the pose of the
scans' frame (``header.frame_id`` of the first scan) in the root of its tree,
chained through ``/tf`` and ``/tf_static``, planar (x, y, yaw).

Errors (all :class:`~dtem.tools.logs.LogError`)::

    LogFormatError
    ├── BagError          the bag cannot be read (damaged, unsupported storage)
    └── BagTopicError     a topic is missing, of the wrong type, or ambiguous;
                          the message lists the bag's topics and types
"""

from __future__ import annotations

import bisect
import logging
import math
import os
from collections.abc import Generator, Iterable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dtem.core.types import Pose

from .logs import LogFormatError, LogReadError, Scan

__all__ = [
    "LASER_SCAN",
    "ODOMETRY",
    "POSE_HOLD",
    "TF",
    "BagError",
    "BagKind",
    "BagLog",
    "BagTopicError",
    "add_topic_args",
    "bag_kind",
    "bag_topics",
    "count_bag_scans",
    "laser_scan_message",
    "log_source",
    "odometry_message",
    "read_bag",
    "require_rosbags",
    "scan_ranges",
    "stamp_seconds",
    "time_stamp",
    "write_bag",
    "yaw_of",
]

logger = logging.getLogger(__name__)

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"
POSE_HOLD = 1.0
"""Seconds a scan outside the pose stream's span still takes its nearest pose."""

BagKind = Literal["rosbag2", "rosbag1"]
Storage = Literal["mcap", "sqlite3", "rosbag1"]

_MCAP_MAGIC = b"\x89MCAP0\r\n"
_SQLITE_MAGIC = b"SQLite format 3\x00"
_ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"


class BagError(LogFormatError):
    """The bag cannot be read: damaged, or a storage or format rosbags does not read."""


class BagTopicError(LogFormatError):
    """A requested topic is missing or of the wrong type, or the choice is ambiguous.

    ``topics`` maps each topic of the bag to its message type.
    """

    def __init__(self, message: str, topics: dict[str, str]) -> None:
        listing = ", ".join(f"{t} ({typ})" for t, typ in sorted(topics.items())) or "none"
        super().__init__(f"{message}; the bag's topics: {listing}")
        self.topics = topics


@dataclass(frozen=True)
class BagLog(os.PathLike[str]):
    """A bag with the topics to read from it: a path wherever a log path goes.

    :func:`dtem.tools.logs.read_scans` and friends read the chosen topics;
    ``None`` lets the reader choose (see the module docstring).
    """

    path: Path
    scan_topic: str | None = None
    odom_topic: str | None = None

    def __fspath__(self) -> str:
        return os.fspath(self.path)

    def __str__(self) -> str:
        return os.fspath(self.path)


# -- detection -------------------------------------------------------------------


def _magic(path: Path, n: int = 16) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(n)
    except OSError as exc:
        raise LogReadError(f"{path}: cannot open log: {exc.strerror or exc}") from exc


def bag_kind(path: str | os.PathLike[str]) -> BagKind | None:
    """``"rosbag2"``, ``"rosbag1"``, or None when ``path`` is no bag (from its content)."""
    p = Path(path)
    if p.is_dir():
        return "rosbag2" if (p / "metadata.yaml").is_file() else None
    if not p.is_file():
        return None
    head = _magic(p)
    if head.startswith(_ROSBAG1_MAGIC):
        return "rosbag1"
    if head.startswith((_MCAP_MAGIC, _SQLITE_MAGIC)):
        return "rosbag2"
    return None


def require_rosbags() -> None:
    """Raise :class:`BagError` with the install line when rosbags is missing."""
    import importlib.util

    if importlib.util.find_spec("rosbags") is None:
        raise BagError("reading ROS bags needs rosbags: pip install 'dtem[ros]'")


# -- opening ---------------------------------------------------------------------


@dataclass(frozen=True)
class _Topic:
    name: str
    msgtype: str
    count: int
    connections: tuple[Any, ...]


class _Bag:
    """One open bag of any kind: its topics, raw messages and a type store."""

    def __init__(self, path: Path, stack: ExitStack) -> None:
        require_rosbags()
        from rosbags.typesys import Stores, get_typestore

        kind = bag_kind(path)
        if kind is None:
            raise BagError(f"{path}: not a ROS bag (rosbag2 directory, .mcap, .db3 or .bag)")
        self.path = path
        self.ros1 = kind == "rosbag1"
        self.typestore = get_typestore(Stores.ROS1_NOETIC if self.ros1 else Stores.ROS2_JAZZY)
        try:
            self._reader = self._open(path, kind)
            stack.callback(self._reader.close)
        except Exception as exc:  # rosbags' ReaderError and friends derive from Exception
            raise BagError(f"{path}: cannot read bag: {exc}") from exc
        grouped: dict[str, list[Any]] = {}
        for c in self._reader.connections:
            grouped.setdefault(c.topic, []).append(c)
        self.topics = {
            name: _Topic(
                name,
                conns[0].msgtype,
                sum(int(getattr(c, "msgcount", 0) or 0) for c in conns),
                tuple(conns),
            )
            for name, conns in grouped.items()
        }

    @staticmethod
    def _open(path: Path, kind: BagKind) -> Any:
        if kind == "rosbag1":
            from rosbags.rosbag1 import Reader as Reader1

            reader: Any = Reader1(path)
        elif path.is_dir() or (path.parent / "metadata.yaml").is_file():
            # a file of a rosbag2 directory: the directory's metadata knows it all
            from rosbags.rosbag2 import Reader as Reader2

            reader = Reader2(path if path.is_dir() else path.parent)
        elif _magic(path).startswith(_MCAP_MAGIC):
            # a lone file: rosbags' storage plugin reads it without metadata.yaml
            from rosbags.rosbag2.storage_mcap import McapReader

            reader = McapReader(path)
        else:
            from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

            reader = Sqlite3Reader(path)
        reader.open()
        return reader

    def types(self) -> dict[str, str]:
        return {t.name: t.msgtype for t in self.topics.values()}

    def check_type(self, topic: _Topic) -> None:
        """The bag's type must be the one this module decodes (same hash)."""
        for c in topic.connections:
            digest = getattr(c, "digest", "") or ""
            if not digest:
                continue
            if self.ros1:
                have = self.typestore.generate_msgdef(topic.msgtype)[1]
            else:
                have = self.typestore.hash_rihs01(topic.msgtype)
            if digest != have:
                raise BagError(
                    f"{self.path}: topic {topic.name} has a {topic.msgtype} of another "
                    f"definition (hash {digest}, expected {have})"
                )

    def messages(self, topics: Sequence[_Topic]) -> Generator[tuple[str, int, Any], None, None]:
        """``(topic, bag time in ns, decoded message)`` in bag time order."""
        conns = [c for t in topics for c in t.connections]
        if not conns:
            return
        try:
            for conn, timestamp, raw in self._reader.messages(connections=conns):
                if self.ros1:
                    msg = self.typestore.deserialize_ros1(raw, conn.msgtype)
                else:
                    msg = self.typestore.deserialize_cdr(raw, conn.msgtype)
                yield conn.topic, int(timestamp), msg
        except LogFormatError:
            raise
        except Exception as exc:  # rosbags' reader and serde errors
            raise BagError(f"{self.path}: damaged bag: {exc}") from exc


def _as_bag_path(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    if not p.exists():
        raise LogReadError(f"{p}: cannot open log: no such file")
    return p


def bag_topics(path: str | os.PathLike[str]) -> dict[str, str]:
    """The bag's topics and their message types."""
    with ExitStack() as stack:
        return _Bag(_as_bag_path(path), stack).types()


# -- topic choice ----------------------------------------------------------------


def _scan_topic(bag: _Bag, wanted: str | None) -> _Topic:
    types = bag.types()
    if wanted is not None:
        topic = bag.topics.get(wanted)
        if topic is None:
            raise BagTopicError(f"{bag.path}: no topic {wanted}", types)
        if topic.msgtype != LASER_SCAN:
            raise BagTopicError(
                f"{bag.path}: topic {wanted} is {topic.msgtype}, not {LASER_SCAN}", types
            )
    else:
        scans = [t for t in bag.topics.values() if t.msgtype == LASER_SCAN]
        if len(scans) != 1:
            what = "no" if not scans else "several"
            raise BagTopicError(
                f"{bag.path}: {what} {LASER_SCAN} topics; choose one with --scan-topic", types
            )
        topic = scans[0]
    bag.check_type(topic)
    return topic


def _pose_topics(bag: _Bag, wanted: str | None) -> list[_Topic]:
    """The topics poses come from: one Odometry topic, or /tf (+ /tf_static), or none."""
    types = bag.types()
    if wanted is not None:
        topic = bag.topics.get(wanted)
        if topic is None:
            raise BagTopicError(f"{bag.path}: no topic {wanted}", types)
        if topic.msgtype not in (ODOMETRY, TF):
            raise BagTopicError(
                f"{bag.path}: topic {wanted} is {topic.msgtype}, not {ODOMETRY} or {TF}", types
            )
        chosen = [topic]
    else:
        odoms = [t for t in bag.topics.values() if t.msgtype == ODOMETRY]
        if len(odoms) > 1:
            raise BagTopicError(
                f"{bag.path}: several {ODOMETRY} topics; choose one with --odom-topic", types
            )
        if odoms:
            chosen = odoms
        elif "/tf" in bag.topics and bag.topics["/tf"].msgtype == TF:
            chosen = [bag.topics["/tf"]]
        else:
            return []
    if chosen[0].msgtype == TF:
        static = bag.topics.get("/tf_static")
        if static is not None and static.msgtype == TF and static is not chosen[0]:
            chosen.append(static)
    for t in chosen:
        bag.check_type(t)
    return chosen


# -- decoding --------------------------------------------------------------------


def stamp_seconds(stamp: Any) -> float:
    """A ``builtin_interfaces/msg/Time`` (or ROS 1 time) in seconds."""
    return float(stamp.sec) + float(stamp.nanosec) / 1e9


def time_stamp(t: float) -> tuple[int, int]:
    """``(sec, nanosec)`` of ``t`` seconds, rounded to the nanosecond."""
    sec = math.floor(t)
    ns = round((t - sec) * 1e9)
    if ns >= 1_000_000_000:
        sec, ns = sec + 1, ns - 1_000_000_000
    return int(sec), int(ns)


def yaw_of(q: Any) -> float:
    """The yaw (rotation about z) of a quaternion with ``x y z w``."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def scan_ranges(msg: Any) -> tuple[np.ndarray, float, float, float]:
    """``(ranges, angle_min, angle_max, range_max)`` of a LaserScan, as the module
    docstring says: ``float64`` ranges of shape ``(n,)``, all finite, first beam
    rightmost.

    Raises
    ------
    ValueError
        No beams, or a range limit or the geometry is not finite.
    """
    r = np.asarray(msg.ranges, dtype=np.float64)
    n = r.shape[0]
    if n == 0:
        raise ValueError("a scan without beams")
    hi = float(msg.range_max)
    lo = float(msg.range_min)
    a0, step = float(msg.angle_min), float(msg.angle_increment)
    if not (math.isfinite(hi) and hi > 0.0 and math.isfinite(a0) and math.isfinite(step)):
        raise ValueError(f"range_max {hi}, angle_min {a0}, angle_increment {step}")
    lo = lo if math.isfinite(lo) and 0.0 <= lo <= hi else 0.0
    out = r.copy()
    with np.errstate(invalid="ignore"):
        out[np.isnan(r) | (r < lo) | (r > hi)] = hi
    out[np.isneginf(r)] = lo
    a1 = a0 + (n - 1) * step
    if step < 0.0:  # clockwise sensor: first beam leftmost, reverse to CARMEN's order
        out, a0, a1 = out[::-1].copy(), a1, a0
    return out, a0, a1, hi


def _interpolate(times: list[float], poses: list[Pose], t: float) -> Pose | None:
    if not times:
        return None
    k = bisect.bisect_right(times, t)
    if k and times[k - 1] == t:
        return poses[k - 1]
    if k == 0:
        return poses[0] if times[0] - t <= POSE_HOLD else None
    if k == len(times):
        return poses[-1] if t - times[-1] <= POSE_HOLD else None
    t0, t1 = times[k - 1], times[k]
    (x0, y0, h0), (x1, y1, h1) = poses[k - 1], poses[k]
    w = (t - t0) / (t1 - t0)
    dh = math.atan2(math.sin(h1 - h0), math.cos(h1 - h0))
    return (x0 + w * (x1 - x0), y0 + w * (y1 - y0), h0 + w * dh)


def _compose(a: Pose, b: Pose) -> Pose:
    """Planar ``a ∘ b``: ``b`` expressed in ``a``'s parent frame."""
    x, y, h = a
    c, s = math.cos(h), math.sin(h)
    return (x + c * b[0] - s * b[1], y + s * b[0] + c * b[1], h + b[2])


class _TfTree:
    """Latest planar transform of each child frame; poses of one frame in its root."""

    def __init__(self) -> None:
        self.parent: dict[str, tuple[str, Pose]] = {}

    def update(self, msg: Any) -> float | None:
        latest = None
        for tf in msg.transforms:
            tr, q = tf.transform.translation, tf.transform.rotation
            child = tf.child_frame_id.lstrip("/")
            self.parent[child] = (
                tf.header.frame_id.lstrip("/"),
                (float(tr.x), float(tr.y), yaw_of(q)),
            )
            t = stamp_seconds(tf.header.stamp)
            latest = t if latest is None else max(latest, t)
        return latest

    def pose(self, frame: str) -> Pose | None:
        pose: Pose = (0.0, 0.0, 0.0)
        seen = {frame}
        while frame in self.parent:
            frame, tf = self.parent[frame]
            pose = _compose(tf, pose)
            if frame in seen:
                return None  # a cycle: no root
            seen.add(frame)
        return pose


def _pose_stream(
    bag: _Bag, topics: list[_Topic], scan_frame: str | None
) -> tuple[list[float], list[Pose]]:
    """Times (non-decreasing) and poses of the pose topics."""
    times: list[float] = []
    poses: list[Pose] = []
    tree = _TfTree()

    def add(t: float, pose: Pose) -> None:
        if times and t < times[-1]:
            return  # out of order: keep the stream monotonic, interpolation needs it
        if times and t == times[-1]:
            poses[-1] = pose
            return
        times.append(t)
        poses.append(pose)

    for topic, _, msg in bag.messages(topics):
        if bag.topics[topic].msgtype == ODOMETRY:
            p = msg.pose.pose
            add(
                stamp_seconds(msg.header.stamp),
                (float(p.position.x), float(p.position.y), yaw_of(p.orientation)),
            )
            continue
        t = tree.update(msg)
        if topic == "/tf_static" or t is None or scan_frame is None:
            continue
        pose = tree.pose(scan_frame.lstrip("/"))
        if pose is not None:
            add(t, pose)
    return times, poses


def _first_frame(bag: _Bag, topic: _Topic) -> str | None:
    messages = bag.messages([topic])
    try:
        for _, _, msg in messages:
            return str(msg.header.frame_id)
        return None
    finally:
        messages.close()  # the reader's cursor, now


def _bag_scans(path: Path, scan_topic: str | None, odom_topic: str | None) -> Iterator[Scan]:
    with ExitStack() as stack:
        bag = _Bag(path, stack)
        scans = _scan_topic(bag, scan_topic)
        pose_topics = _pose_topics(bag, odom_topic)
        frame = _first_frame(bag, scans) if pose_topics else None
        times, poses = _pose_stream(bag, pose_topics, frame) if pose_topics else ([], [])
        if pose_topics and not times:
            logger.warning("%s: no usable pose on %s", path, pose_topics[0].name)
        last = -math.inf
        clamped = 0
        bad = 0
        index = 0
        for _, stamp_ns, msg in bag.messages([scans]):
            try:
                ranges, a0, a1, hi = scan_ranges(msg)
            except ValueError as exc:
                bad += 1
                if bad <= 5:
                    logger.warning("%s: skipped bad scan at %d ns: %s", path, stamp_ns, exc)
                continue
            t = stamp_seconds(msg.header.stamp)
            if t == 0.0:
                t = stamp_ns / 1e9  # no stamp: the recorder's clock
            if t < last:
                clamped += 1
                t = last
            last = t
            yield Scan(t, ranges, _interpolate(times, poses, t), hi, index, a0, a1)
            index += 1
        if bad:
            logger.warning("%s: skipped %d bad scan(s) in total", path, bad)
        if clamped:
            logger.warning(
                "%s: %d scan time(s) went backwards; each was given the previous scan's time",
                path,
                clamped,
            )
        if index == 0:
            raise LogFormatError(f"{path}: no usable scans on {scans.name}")


def read_bag(
    path: str | os.PathLike[str],
    *,
    scan_topic: str | None = None,
    odom_topic: str | None = None,
) -> Iterator[Scan]:
    """Scans of a ROS bag, in bag order, with poses (see the module docstring).

    Parameters
    ----------
    path
        A rosbag2 directory, a ``.mcap`` / ``.db3`` file, or a ROS 1 ``.bag``;
        a :class:`BagLog` brings its own topics.
    scan_topic, odom_topic
        Topics to read; ``None``: the reader chooses.

    Yields
    ------
    Scan
        ``ranges`` ``float64`` of shape ``(n,)``; ``t`` never decreases.

    Raises
    ------
    LogReadError
        The path does not exist (at once).
    BagError, BagTopicError
        The bag cannot be read, or its topics do not fit (on first iteration).
    """
    if isinstance(path, BagLog):
        scan_topic = scan_topic if scan_topic is not None else path.scan_topic
        odom_topic = odom_topic if odom_topic is not None else path.odom_topic
    return _bag_scans(_as_bag_path(path), scan_topic, odom_topic)


def count_bag_scans(path: str | os.PathLike[str], *, scan_topic: str | None = None) -> int:
    """How many messages the scan topic holds (from the bag's index, cheap)."""
    if isinstance(path, BagLog) and scan_topic is None:
        scan_topic = path.scan_topic
    with ExitStack() as stack:
        bag = _Bag(_as_bag_path(path), stack)
        topic = _scan_topic(bag, scan_topic)
        if topic.count:
            return topic.count
        return sum(1 for _ in bag.messages([topic]))


# -- writing ---------------------------------------------------------------------


def _header(typestore: Any, t: float, frame_id: str) -> Any:
    sec, ns = time_stamp(t)
    types = typestore.types
    stamp = types["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns)
    header = types["std_msgs/msg/Header"]
    if "seq" in header.__dataclass_fields__:  # ROS 1
        return header(seq=0, stamp=stamp, frame_id=frame_id)
    return header(stamp=stamp, frame_id=frame_id)


def laser_scan_message(
    typestore: Any, scan: Scan, *, frame_id: str = "laser", range_max: float | None = None
) -> Any:
    """A ``sensor_msgs/msg/LaserScan`` of ``scan`` (ranges as ``float32``).

    ``range_max``: the sensor's maximum where the scan does not state one
    (default: its longest reading).
    """
    n = scan.ranges.shape[0]
    a0 = -math.pi / 2 if scan.angle_min is None else scan.angle_min
    a1 = math.pi / 2 if scan.angle_max is None else scan.angle_max
    hi = scan.max_range or range_max or float(np.max(scan.ranges))
    return typestore.types[LASER_SCAN](
        header=_header(typestore, scan.t, frame_id),
        angle_min=a0,
        angle_max=a1,
        angle_increment=(a1 - a0) / (n - 1) if n > 1 else 0.0,
        time_increment=0.0,
        scan_time=0.0,
        range_min=0.0,
        range_max=hi,
        ranges=np.asarray(scan.ranges, dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32),
    )


def _quaternion(typestore: Any, yaw: float) -> Any:
    return typestore.types["geometry_msgs/msg/Quaternion"](
        x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
    )


def odometry_message(
    typestore: Any, t: float, pose: Pose, *, frame_id: str = "odom", child: str = "laser"
) -> Any:
    """A ``nav_msgs/msg/Odometry`` with ``pose`` (x, y, θ) at time ``t``, no twist."""
    types = typestore.types
    zeros = np.zeros(36, dtype=np.float64)
    vec = types["geometry_msgs/msg/Vector3"]
    return types[ODOMETRY](
        header=_header(typestore, t, frame_id),
        child_frame_id=child,
        pose=types["geometry_msgs/msg/PoseWithCovariance"](
            pose=types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=pose[0], y=pose[1], z=0.0),
                orientation=_quaternion(typestore, pose[2]),
            ),
            covariance=zeros,
        ),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](
            twist=types["geometry_msgs/msg/Twist"](
                linear=vec(x=0.0, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=0.0)
            ),
            covariance=zeros.copy(),
        ),
    )


def write_bag(
    path: str | os.PathLike[str],
    scans: Iterable[Scan],
    *,
    storage: Storage = "mcap",
    scan_topic: str = "/scan",
    odom_topic: str | None = "/odom",
    range_max: float | None = None,
) -> int:
    """Write ``scans`` as a bag: LaserScans on ``scan_topic`` and, for scans with a
    pose, Odometry on ``odom_topic`` at the same stamp; returns the scans written.

    ``storage``: ``"mcap"`` or ``"sqlite3"`` (a rosbag2 directory ``path``) or
    ``"rosbag1"`` (a ``.bag`` file ``path``). Meant for tests and for trying
    dtem's bag input on the shared logs.
    """
    require_rosbags()
    from rosbags.typesys import Stores, get_typestore

    ros1 = storage == "rosbag1"
    typestore = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_JAZZY)
    with ExitStack() as stack:
        writer: Any
        if ros1:
            from rosbags.rosbag1 import Writer as Writer1

            writer = stack.enter_context(Writer1(Path(path)))
            serialize = typestore.serialize_ros1
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Writer2

            plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
            writer = stack.enter_context(
                Writer2(Path(path), version=Writer2.VERSION_LATEST, storage_plugin=plugin)
            )
            serialize = typestore.serialize_cdr
        scan_conn = writer.add_connection(scan_topic, LASER_SCAN, typestore=typestore)
        odom_conn = None
        n = 0
        for s in scans:
            sec, ns = time_stamp(s.t)
            stamp = sec * 1_000_000_000 + ns
            msg = laser_scan_message(typestore, s, range_max=range_max)
            writer.write(scan_conn, stamp, serialize(msg, LASER_SCAN))
            if odom_topic is not None and s.pose is not None:
                if odom_conn is None:
                    odom_conn = writer.add_connection(odom_topic, ODOMETRY, typestore=typestore)
                odom = odometry_message(typestore, s.t, s.pose)
                writer.write(odom_conn, stamp, serialize(odom, ODOMETRY))
            n += 1
    return n


# -- command line ----------------------------------------------------------------


def add_topic_args(parser: Any) -> None:
    """``--scan-topic`` / ``--odom-topic`` for commands that read a log."""
    g = parser.add_argument_group("ROS bags")
    g.add_argument(
        "--scan-topic",
        metavar="TOPIC",
        help=f"{LASER_SCAN} topic of a bag (default: its only one)",
    )
    g.add_argument(
        "--odom-topic",
        metavar="TOPIC",
        help=f"{ODOMETRY} topic or /tf for the poses (evaluation and display only; "
        "default: the only Odometry topic, else /tf)",
    )


def log_source(log: str, scan_topic: str | None, odom_topic: str | None) -> str | BagLog:
    """The log argument of a command: a :class:`BagLog` when topics are chosen.

    Raises
    ------
    LogFormatError
        Topics are chosen for a log that is no bag.
    """
    if scan_topic is None and odom_topic is None:
        return log
    if bag_kind(log) is None:
        raise LogFormatError(f"{log}: --scan-topic/--odom-topic are for ROS bags; this is none")
    return BagLog(Path(log), scan_topic, odom_topic)
