"""``dtem ros2 bridge``: map a live ROS 2 robot over rmw_zenoh, with no ROS installed.

ROS 2 with ``rmw_zenoh`` puts every topic on a Zenoh key and announces every
node, publisher and subscription with a liveliness token (ros2/rmw_zenoh,
``docs/design.md``)::

    <domain>/<topic>/<dds type>/<type hash>                       data
    @ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/<node>
             [/<mangled topic>/<dds type>/<type hash>/<qos>]      discovery

with the DDS type name ``pkg::msg::dds_::Type_``, the REP 2011 type hash
``RIHS01_<sha256>``, ``/`` mangled to ``%`` in token chunks, and an
attachment on every sample (sequence number and source time as little-endian
int64, then the 16-byte publisher GID after its length byte).

The bridge joins that Zenoh network (by default the ROS router at
``tcp/localhost:7447``) as a ROS node (``NN`` token, default name ``dtem``):

- it subscribes to ``--scan`` (``sensor_msgs/msg/LaserScan``, ``MS`` token),
  decodes the CDR payload with rosbags' type store, turns it into a sample as
  :mod:`dtem.tools.bags` does for bags (REP 117 ranges, CARMEN bearing order)
  and publishes it to ``dtem/<mesh>/<modality>/samples``, where a normal
  ``dtem node`` maps it; ``--odom`` (``nav_msgs/msg/Odometry``) gives the pose
  carried with each sample (display and evaluation only, never mapping);
- it publishes back (``MP`` tokens, so ``ros2 topic echo`` and rviz see them)
  the node's top hypothesis as ``geometry_msgs/msg/PoseWithCovarianceStamped``
  (the pose of the recognised place, covariance from the activity-weighted
  spread of the hypotheses' poses around it) and the whole activity list as
  JSON in a ``std_msgs/msg/String``;
- it watches the ROS graph's tokens and logs the publishers of its topics,
  warning when one announces another definition (type hash) of the type.

``dtem ros2 play LOG`` is the other side, for trying this without a robot:
it publishes the scans of a bag or log as LaserScan and Odometry on rmw_zenoh
keys, paced by their stamps, like ``ros2 bag play`` of those two topics.

Samples whose type hash is neither the expected one nor ``TypeHashNotSupported``
(Humble's rmw_zenoh), or that do not decode, are dropped, logged and counted
(:attr:`Ros2Bridge.counts`); the bridge keeps running.

Key assembly is written here on top of rosbags (which serialises CDR and
computes RIHS01 hashes from its bundled definitions of each distro) rather
than taken from ``zenoh-ros2-sdk`` (it clones ROS message repositories from
GitHub at run time to learn the types, and is an alpha with a loose Zenoh pin)
or ``pamoja-ros2`` (a facade over a compiled core with CDR helpers for
``Twist`` only, so rosbags would still be needed): docs/ros2.md says more.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import queue
import struct
import threading
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from dtem.core.errors import DtemError

__all__ = [
    "ACTIVITY_TYPE",
    "DEFAULT_QOS",
    "POSE_TYPE",
    "BridgeConfig",
    "Ros2Bridge",
    "Ros2Error",
    "attachment",
    "dds_type_name",
    "entity_token",
    "mangle",
    "node_token",
    "parse_attachment",
    "pose_message",
    "register",
    "topic_key",
    "type_hash",
    "typestore",
]

log = logging.getLogger("dtem.ros2")

POSE_TYPE = "geometry_msgs/msg/PoseWithCovarianceStamped"
ACTIVITY_TYPE = "std_msgs/msg/String"
SCAN_TYPE = "sensor_msgs/msg/LaserScan"
ODOM_TYPE = "nav_msgs/msg/Odometry"
NO_HASH = "TypeHashNotSupported"  # what rmw_zenoh on Humble announces
DEFAULT_QOS = "::,10:,:,:,,"
"""rmw_zenoh's compact QoS of a reliable, volatile, keep-last-10 endpoint (its
``qos_to_keyexpr``: fields equal to the defaults are left empty)."""
DEFAULT_ROUTER = "tcp/localhost:7447"
_DISTROS = ("humble", "jazzy", "kilted")


class Ros2Error(DtemError, ValueError):  # type: ignore[misc, unused-ignore]  # mypy may not see dtem
    """A ROS name, type or option the bridge cannot use."""


# -- rmw_zenoh names ------------------------------------------------------------


def _qualified(topic: str) -> str:
    """The fully qualified name of ``topic`` (leading ``/``, no trailing one)."""
    name = "/" + topic.strip().strip("/")
    if name == "/" or "//" in name or any(c in name for c in " *$#?%"):
        raise Ros2Error(f"topic {topic!r}: not a ROS topic name")
    return name


def dds_type_name(msgtype: str) -> str:
    """``pkg/msg/Type`` as DDS names it in CDR: ``pkg::msg::dds_::Type_``."""
    parts = msgtype.split("/")
    if len(parts) != 3 or not all(parts):
        raise Ros2Error(f"type {msgtype!r}: expected package/msg/Type")
    pkg, ns, name = parts
    return f"{pkg}::{ns}::dds_::{name}_"


def mangle(name: str) -> str:
    """A name as a single key chunk of a liveliness token: ``/`` becomes ``%``."""
    return name.replace("/", "%") if name else "%"


def topic_key(domain: int, topic: str, msgtype: str, hash_: str) -> str:
    """The data key of ``topic``: ``<domain>/<topic>/<dds type>/<hash>``."""
    return f"{domain}/{_qualified(topic)[1:]}/{dds_type_name(msgtype)}/{hash_}"


def node_token(domain: int, zid: str, node_id: int, node: str, namespace: str = "") -> str:
    """The liveliness token of a node (kind ``NN``)."""
    ns = mangle(_qualified(namespace)) if namespace else "%"
    return f"@ros2_lv/{domain}/{zid}/{node_id}/{node_id}/NN/%/{ns}/{node}"


def entity_token(
    domain: int,
    zid: str,
    node_id: int,
    entity_id: int,
    kind: str,
    node: str,
    topic: str,
    msgtype: str,
    hash_: str,
    *,
    namespace: str = "",
    qos: str = DEFAULT_QOS,
) -> str:
    """The liveliness token of a publisher (``MP``) or subscription (``MS``)."""
    if kind not in ("MP", "MS"):
        raise Ros2Error(f"entity kind {kind!r}: MP or MS")
    ns = mangle(_qualified(namespace)) if namespace else "%"
    return (
        f"@ros2_lv/{domain}/{zid}/{node_id}/{entity_id}/{kind}/%/{ns}/{node}/"
        f"{mangle(_qualified(topic))}/{dds_type_name(msgtype)}/{hash_}/{qos}"
    )


_ATTACHMENT = struct.Struct("<qqB")


def attachment(seq: int, stamp_ns: int, gid: bytes) -> bytes:
    """The attachment rmw_zenoh puts on each sample: seq, source time, GID."""
    if len(gid) != 16:
        raise Ros2Error(f"a GID has 16 bytes, got {len(gid)}")
    return _ATTACHMENT.pack(seq, stamp_ns, len(gid)) + gid


def parse_attachment(data: bytes) -> tuple[int, int, bytes]:
    """``(seq, source time ns, gid)`` of an rmw_zenoh attachment."""
    if len(data) < _ATTACHMENT.size:
        raise Ros2Error(f"attachment of {len(data)} bytes is too short")
    seq, stamp, n = _ATTACHMENT.unpack_from(data)
    gid = data[_ATTACHMENT.size : _ATTACHMENT.size + n]
    if len(gid) != n:
        raise Ros2Error("attachment GID is truncated")
    return seq, stamp, gid


def typestore(distro: str = "jazzy") -> Any:
    """rosbags' type store of a ROS 2 distribution."""
    from rosbags.typesys import Stores, get_typestore

    if distro not in _DISTROS:
        raise Ros2Error(f"distro {distro!r}: one of {', '.join(_DISTROS)}")
    return get_typestore(getattr(Stores, f"ROS2_{distro.upper()}"))


def type_hash(msgtype: str, distro: str = "jazzy") -> str:
    """The RIHS01 type hash rmw_zenoh puts in keys (Humble announces none)."""
    if distro == "humble":
        return NO_HASH
    return str(typestore(distro).hash_rihs01(msgtype))


# -- messages out --------------------------------------------------------------


def pose_message(ts: Any, t: float, frame_id: str, hypotheses: Sequence[Any]) -> Any | None:
    """A ``PoseWithCovarianceStamped`` of the top hypothesis of an activity list.

    The mean is the top hypothesis' pose (where its receptor was learned); the
    covariance (x, y, yaw; row-major 6×6) is the activity-weighted spread of
    all hypotheses' poses around it. None when the top hypothesis has no pose.
    """
    from .bags import time_stamp

    if not hypotheses or hypotheses[0].pose is None:
        return None
    x0, y0, h0 = hypotheses[0].pose
    acc = [[0.0] * 3 for _ in range(3)]
    total = 0.0
    for h in hypotheses:
        if h.pose is None:
            continue
        wgt = max(float(h.activity), 0.0)
        d = (
            h.pose[0] - x0,
            h.pose[1] - y0,
            math.atan2(math.sin(h.pose[2] - h0), math.cos(h.pose[2] - h0)),
        )
        for i in range(3):
            for j in range(3):
                acc[i][j] += wgt * d[i] * d[j]
        total += wgt
    cov = [0.0] * 36
    idx = (0, 1, 5)  # x, y, rotation about z
    for i in range(3):
        for j in range(3):
            cov[idx[i] * 6 + idx[j]] = acc[i][j] / total if total > 0 else 0.0
    types = ts.types
    sec, ns = time_stamp(t)
    import numpy as np

    return types[POSE_TYPE](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns), frame_id=frame_id
        ),
        pose=types["geometry_msgs/msg/PoseWithCovariance"](
            pose=types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=x0, y=y0, z=0.0),
                orientation=types["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=math.sin(h0 / 2), w=math.cos(h0 / 2)
                ),
            ),
            covariance=np.array(cov, dtype=np.float64),
        ),
    )


def activity_json(lst: Any) -> str:
    """An activity list as the JSON the activity topic carries."""
    return json.dumps(
        {
            "t": lst.t,
            "modality": lst.modality,
            "continuity": lst.continuity,
            "receptors": lst.receptors,
            "hypotheses": [
                {
                    "id": h.id,
                    "activity": h.activity,
                    "pose": None if h.pose is None else list(h.pose),
                    "label": h.label,
                    "landmark": h.landmark,
                }
                for h in lst.hypotheses
            ],
        }
    )


# -- the bridge ------------------------------------------------------------------


@dataclass(frozen=True)
class BridgeConfig:
    mesh: str
    modality: str = "laser"
    scan: str = "/scan"
    odom: str | None = None
    domain: int = 0
    node: str = "dtem"
    namespace: str = ""
    pose_topic: str = "/dtem/pose"
    activity_topic: str = "/dtem/activity"
    frame_id: str | None = None
    """Frame of the published poses; default: the odometry's ``header.frame_id``."""
    distro: str = "jazzy"


class _RosPublisher:
    def __init__(self, session: Any, key: str, token: str) -> None:
        import zenoh

        self.key = key
        self.token = token
        self._pub: Any = session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._tok: Any = session.liveliness().declare_token(token)
        self._gid = hashlib.sha256(token.encode()).digest()[:16]  # stable, unique per entity
        self._seq = 0

    def put(self, payload: bytes, stamp_ns: int | None = None) -> None:
        """Publish with rmw_zenoh's attachment (source time: ``stamp_ns`` or now)."""
        self._seq += 1
        when = time.time_ns() if stamp_ns is None else stamp_ns
        self._pub.put(payload, attachment=attachment(self._seq, when, self._gid))

    def wait_matching(self, timeout: float) -> bool:
        """Wait until a subscriber matches (a matching listener, no polling)."""
        found = threading.Event()

        def on_status(st: Any) -> None:
            if st.matching:
                found.set()

        listener: Any = self._pub.declare_matching_listener(on_status)
        try:
            return bool(getattr(self._pub.matching_status, "matching", False)) or found.wait(
                timeout
            )
        finally:
            listener.undeclare()

    def close(self) -> None:
        self._tok.undeclare()
        self._pub.undeclare()


class Ros2Bridge:
    """ROS 2 topics over rmw_zenoh in and out of one modality of a dtem mesh.

    ``session`` is an open :class:`zenoh.Session` that reaches both the ROS
    graph and the mesh. Zenoh callbacks only enqueue; one thread decodes and
    publishes. ``counts`` tells what happened: ``scans``, ``samples``,
    ``poses``, ``lists``, and ``rejected:<reason>``.
    """

    def __init__(self, session: Any, config: BridgeConfig) -> None:
        from dtem.mesh import keys

        self.session = session
        self.cfg = config
        keys.check_name(config.mesh, "mesh")
        keys.check_name(config.modality, "modality")
        if not 0 <= config.domain <= 232:
            raise Ros2Error(f"domain {config.domain}: ROS_DOMAIN_ID is 0 to 232")
        self.ts = typestore(config.distro)
        self.zid = str(session.zid())
        self.counts: Counter[str] = Counter()
        self.publishers: dict[str, set[str]] = {}  # topic -> tokens of its ROS publishers
        self._q: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self._handles: list[Any] = []
        self._ros_pubs: dict[str, _RosPublisher] = {}
        self._thread: threading.Thread | None = None
        self._pose: tuple[float, float, float] | None = None
        self._frame = config.frame_id
        self._last_t = -math.inf
        self._samples_key = keys.samples(config.mesh, config.modality)
        self._activity_key = keys.activity(config.mesh, config.modality)
        self.keys: dict[str, str] = {}
        self.tokens: list[str] = []
        self._hashes: dict[str, str] = {}

    def _hash(self, msgtype: str) -> str:
        h = self._hashes.get(msgtype)
        if h is None:  # computing one walks the type's definitions: once per type
            h = self._hashes[msgtype] = type_hash(msgtype, self.cfg.distro)
        return h

    def start(self) -> None:
        """Declare the node, its subscriptions and publishers, and start the thread."""
        import zenoh

        c, s = self.cfg, self.session
        lv = s.liveliness()
        nn = node_token(c.domain, self.zid, 0, c.node, c.namespace)
        self._handles.append(lv.declare_token(nn))
        self.tokens.append(nn)
        eid = 1
        subs = [("scan", c.scan, SCAN_TYPE)]
        if c.odom:
            subs.append(("odom", c.odom, ODOM_TYPE))
        for kind, topic, msgtype in subs:
            key = topic_key(c.domain, topic, msgtype, self._hash(msgtype))
            self.keys[kind] = key
            # any hash: a wrong one is reported and counted, not silently unheard
            wild = key.rsplit("/", 1)[0] + "/*"
            self._handles.append(s.declare_subscriber(wild, self._enqueue(kind)))
            tok = entity_token(
                c.domain, self.zid, 0, eid, "MS", c.node, topic, msgtype, self._hash(msgtype),
                namespace=c.namespace,
            )  # fmt: skip
            self._handles.append(lv.declare_token(tok))
            self.tokens.append(tok)
            eid += 1
        for kind, topic, msgtype in (
            ("pose", c.pose_topic, POSE_TYPE),
            ("activity", c.activity_topic, ACTIVITY_TYPE),
        ):
            key = topic_key(c.domain, topic, msgtype, self._hash(msgtype))
            tok = entity_token(
                c.domain, self.zid, 0, eid, "MP", c.node, topic, msgtype, self._hash(msgtype),
                namespace=c.namespace,
            )  # fmt: skip
            self._ros_pubs[kind] = _RosPublisher(s, key, tok)
            self.keys[kind] = key
            self.tokens.append(tok)
            eid += 1
        self._samples = s.declare_publisher(
            self._samples_key, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._handles.append(s.declare_subscriber(self._activity_key, self._enqueue("dtem")))
        self._handles.append(
            lv.declare_subscriber(f"@ros2_lv/{c.domain}/**", self._enqueue_live, history=True)
        )
        self._thread = threading.Thread(target=self._loop, name="dtem-ros2", daemon=True)
        self._thread.start()
        log.info("ros2 bridge up: %s", self.keys)

    def _enqueue(self, kind: str) -> Any:
        import zenoh

        put = self._q.put

        def on_sample(sample: Any) -> None:
            put((kind, (str(sample.key_expr), sample.payload.to_bytes())))

        return zenoh.handlers.Callback(on_sample, indirect=False)

    def _enqueue_live(self, sample: Any) -> None:
        import zenoh

        self._q.put(("live", (str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)))

    def stop(self) -> None:
        """Undeclare everything and join the thread (what was queued is handled)."""
        if self._thread is not None:
            self._q.put(("stop", None))
            self._thread.join(30)
            self._thread = None
        for h in reversed(self._handles):
            h.undeclare()
        self._handles.clear()
        for p in self._ros_pubs.values():
            p.close()
        self._ros_pubs.clear()
        samples = getattr(self, "_samples", None)
        if samples is not None:
            samples.undeclare()
            self._samples = None

    # ------------------------------------------------------------- the thread
    def _loop(self) -> None:
        handlers = {
            "scan": self._on_scan,
            "odom": self._on_odom,
            "dtem": self._on_activity,
            "live": self._on_live,
        }
        while True:
            kind, item = self._q.get()
            if kind == "stop":
                return
            try:
                handlers[kind](item)
            except Exception:  # keep bridging; the reason is logged and counted
                log.exception("ros2 bridge failed on %s", kind)
                self.counts["rejected:internal"] += 1

    def _reject(self, reason: str, detail: str) -> None:
        self.counts[f"rejected:{reason}"] += 1
        n = self.counts[f"rejected:{reason}"]
        if n <= 5 or n % 1000 == 0:
            log.warning("dropped (%s, %d so far): %s", reason, n, detail)

    def _decode(self, key: str, payload: bytes, msgtype: str) -> Any | None:
        got = key.rsplit("/", 1)[-1]
        if got not in (self._hash(msgtype), NO_HASH):
            self._reject("type_hash", f"{key}: expected {self._hash(msgtype)}")
            return None
        try:
            return self.ts.deserialize_cdr(payload, msgtype)
        except Exception as exc:  # rosbags' SerdeError and struct errors
            self._reject("bad_cdr", f"{key}: {exc}")
            return None

    def _on_odom(self, item: tuple[str, bytes]) -> None:
        from .bags import yaw_of

        msg = self._decode(*item, ODOM_TYPE)
        if msg is None:
            return
        p = msg.pose.pose
        pose = (float(p.position.x), float(p.position.y), yaw_of(p.orientation))
        if not all(math.isfinite(v) for v in pose):
            self._reject("bad_odom", "pose is not finite")
            return
        self._pose = pose
        if self.cfg.frame_id is None:
            self._frame = str(msg.header.frame_id) or "odom"
        self.counts["odom"] += 1

    def _on_scan(self, item: tuple[str, bytes]) -> None:
        import numpy as np

        from dtem import wire as w

        from .bags import scan_ranges, stamp_seconds

        msg = self._decode(*item, SCAN_TYPE)
        if msg is None:
            return
        self.counts["scans"] += 1
        try:
            ranges, _, _, _ = scan_ranges(msg)
        except ValueError as exc:
            self._reject("bad_scan", str(exc))
            return
        t = stamp_seconds(msg.header.stamp) or time.time()
        if t < self._last_t:
            self._reject("time_backwards", f"scan at {t} after {self._last_t}")
            return
        self._last_t = t
        sample = w.Sample(t=t, x=np.ascontiguousarray(ranges, dtype=np.float32), pose=self._pose)
        self._samples.put(w.encode(sample))
        self.counts["samples"] += 1

    def _on_activity(self, item: tuple[str, bytes]) -> None:
        from dtem import wire as w
        from dtem.core.errors import InputError

        try:
            lst = w.decode(item[1], (w.ActivityList,))
        except InputError as exc:
            self._reject("bad_activity", str(exc))
            return
        self.counts["lists"] += 1
        text = self.ts.types[ACTIVITY_TYPE](data=activity_json(lst))
        self._ros_pubs["activity"].put(bytes(self.ts.serialize_cdr(text, ACTIVITY_TYPE)))
        msg = pose_message(self.ts, lst.t, self._frame or "odom", lst.hypotheses)
        if msg is not None:
            self._ros_pubs["pose"].put(bytes(self.ts.serialize_cdr(msg, POSE_TYPE)))
            self.counts["poses"] += 1

    def _on_live(self, item: tuple[str, bool]) -> None:
        key, alive = item
        parts = key.split("/")
        # @ros2_lv/<d>/<zid>/<nid>/<eid>/<kind>/<enclave>/<ns>/<node>/<topic>/<type>/<hash>/<qos>
        if len(parts) < 13 or parts[5] != "MP" or parts[2] == self.zid:
            return
        topic = parts[9].replace("%", "/")
        wanted = {self.cfg.scan: SCAN_TYPE}
        if self.cfg.odom:
            wanted[self.cfg.odom] = ODOM_TYPE
        for name, msgtype in wanted.items():
            if _qualified(name) != topic:
                continue
            seen = self.publishers.setdefault(name, set())
            if not alive:
                seen.discard(key)
                continue
            seen.add(key)
            node = parts[8]
            if parts[10] != dds_type_name(msgtype):
                log.warning("%s is published by node %s as %s, not %s", name, node, parts[10],
                            msgtype)  # fmt: skip
            elif parts[11] not in (self._hash(msgtype), NO_HASH):
                log.warning(
                    "%s is published by node %s with type hash %s, not %s: another "
                    "definition of %s (--distro?)",
                    name, node, parts[11], self._hash(msgtype), msgtype,
                )  # fmt: skip
            else:
                log.info("%s is published by node %s", name, node)


# -- command line ----------------------------------------------------------------


def register(subparsers: Any) -> None:
    from dtem.mesh.session import add_zenoh_args

    p: argparse.ArgumentParser = subparsers.add_parser(
        "ros2",
        help="bridge a live ROS 2 robot (rmw_zenoh) to a mesh, no ROS installed",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="ros2_command", metavar="SUBCOMMAND", required=True)
    b: argparse.ArgumentParser = sub.add_parser(
        "bridge",
        help="LaserScans in as a modality's samples; poses and activity back as ROS topics",
        description="Subscribe to a LaserScan topic (and Odometry) over rmw_zenoh, feed "
        "them to dtem/M/MOD/samples, publish the top hypothesis as "
        "geometry_msgs/msg/PoseWithCovarianceStamped and the activity list as JSON in a "
        "std_msgs/msg/String. Without --connect/--config it connects to the ROS router "
        f"at {DEFAULT_ROUTER}. See docs/ros2.md.",
    )
    b.add_argument("--mesh", required=True, help="mesh name")
    b.add_argument("--modality", default="laser", help="the modality fed (default laser)")
    b.add_argument("--scan", default="/scan", metavar="TOPIC", help="LaserScan topic (/scan)")
    b.add_argument("--odom", metavar="TOPIC", help="Odometry topic for the samples' poses")
    b.add_argument("--domain", type=int, default=0, metavar="ID", help="ROS_DOMAIN_ID (default 0)")
    b.add_argument("--node", default="dtem", help="ROS node name of the bridge (default dtem)")
    b.add_argument("--namespace", default="", help="ROS namespace of the node (default none)")
    b.add_argument("--pose-topic", default="/dtem/pose", metavar="TOPIC")
    b.add_argument("--activity-topic", default="/dtem/activity", metavar="TOPIC")
    b.add_argument(
        "--frame-id", metavar="FRAME", help="frame of the poses (default: the odometry's)"
    )
    b.add_argument(
        "--distro",
        choices=_DISTROS,
        default="jazzy",
        help="the robot's ROS 2 distribution, for type hashes (default jazzy)",
    )
    add_zenoh_args(b)
    b.set_defaults(func=run_bridge)

    pl: argparse.ArgumentParser = sub.add_parser(
        "play",
        help="publish a bag's or log's scans as a ROS 2 robot would (/scan, /odom over rmw_zenoh)",
        description="Publish the scans of a bag or log (LaserScan on --scan, their poses as "
        "Odometry on --odom) on rmw_zenoh keys with liveliness tokens, paced by their "
        "stamps: a robot stand-in to try the bridge without ROS. Without --connect/--config "
        f"it connects to {DEFAULT_ROUTER}.",
    )
    pl.add_argument("log", help="a ROS bag, CARMEN log, g2o file or sonar CSV")
    pl.add_argument("--scan", default="/scan", metavar="TOPIC", help="LaserScan topic (/scan)")
    pl.add_argument("--odom", default="/odom", metavar="TOPIC", help="Odometry topic (/odom)")
    pl.add_argument("--domain", type=int, default=0, metavar="ID", help="ROS_DOMAIN_ID (0)")
    pl.add_argument("--node", default="dtem_play", help="ROS node name (default dtem_play)")
    pl.add_argument(
        "--rate", type=float, default=1.0, metavar="R", help="multiple of real time (default 1)"
    )
    pl.add_argument("--limit", type=int, metavar="N", help="scans to publish (default all)")
    pl.add_argument(
        "--wait", type=float, default=10.0, metavar="S",
        help="how long to wait for a subscriber of the scan topic (default 10)",
    )  # fmt: skip
    pl.add_argument("--distro", choices=_DISTROS, default="jazzy")
    from .bags import add_topic_args

    add_topic_args(pl)
    add_zenoh_args(pl)
    pl.set_defaults(func=run_play)


def run_bridge(args: argparse.Namespace) -> int:
    import signal

    from dtem.tools.node_cmd import endpoints

    from dtem.mesh.session import open_session

    from .bags import require_rosbags

    require_rosbags()
    options = _router_options(args)
    cfg = BridgeConfig(
        mesh=args.mesh,
        modality=args.modality,
        scan=args.scan,
        odom=args.odom,
        domain=args.domain,
        node=args.node,
        namespace=args.namespace,
        pose_topic=args.pose_topic,
        activity_topic=args.activity_topic,
        frame_id=args.frame_id,
        distro=args.distro,
    )
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session: Any = open_session(options)
    try:
        bridge = Ros2Bridge(session, cfg)
        bridge.start()
        print(
            f"dtem ros2 bridge: mesh {cfg.mesh}, modality {cfg.modality}, {endpoints(options)}, "
            f"domain {cfg.domain}, node {cfg.node}; in {cfg.scan}"
            + (f" + {cfg.odom}" if cfg.odom else "")
            + f", out {cfg.pose_topic} + {cfg.activity_topic}",
            flush=True,
        )
        stop.wait()
        bridge.stop()
        counts = ", ".join(f"{k} {v}" for k, v in sorted(bridge.counts.items())) or "nothing"
        print(f"dtem ros2 bridge: stopped; {counts}", flush=True)
    finally:
        session.close()
    return 0


def _router_options(args: argparse.Namespace) -> Any:
    from dataclasses import replace

    from dtem.mesh.session import options_from_args

    options = options_from_args(args)
    if not (options.connect or options.config):
        options = replace(options, connect=(DEFAULT_ROUTER,))
    return options


def play(
    session: Any,
    scans: Any,
    *,
    scan: str = "/scan",
    odom: str | None = "/odom",
    domain: int = 0,
    node: str = "dtem_play",
    rate: float | None = 1.0,
    distro: str = "jazzy",
    wait: float = 10.0,
) -> int:
    """Publish ``scans`` (:class:`~dtem.tools.logs.Scan`) as LaserScan and Odometry
    on rmw_zenoh keys, paced at ``rate`` × their stamps (None: at once); returns
    the scans published. Waits up to ``wait`` seconds for a subscriber of the
    scan topic first (a matching listener, no sleep).

    Raises
    ------
    Ros2Error
        No subscriber of the scan topic came in time.
    """
    from .bags import LASER_SCAN, ODOMETRY, laser_scan_message, odometry_message, time_stamp

    ts = typestore(distro)
    zid = str(session.zid())
    tokens = [session.liveliness().declare_token(node_token(domain, zid, 0, node))]
    pubs: dict[str, _RosPublisher] = {}
    topics = [("scan", scan, LASER_SCAN)] + ([("odom", odom, ODOMETRY)] if odom else [])
    try:
        for eid, (kind, topic, msgtype) in enumerate(topics, 1):
            h = type_hash(msgtype, distro)
            pubs[kind] = _RosPublisher(
                session,
                topic_key(domain, topic, msgtype, h),
                entity_token(domain, zid, 0, eid, "MP", node, topic, msgtype, h),
            )
        if not pubs["scan"].wait_matching(wait):
            raise Ros2Error(f"no subscriber of {scan} on domain {domain} within {wait:g} s")
        t0: tuple[float, float] | None = None
        n = 0
        for s in scans:
            if rate is not None:
                now = time.monotonic()
                if t0 is None:
                    t0 = (s.t, now)
                due = t0[1] + (s.t - t0[0]) / rate
                if due > now:
                    time.sleep(due - now)  # pacing to the log's clock
            sec, ns = time_stamp(s.t)
            stamp = sec * 1_000_000_000 + ns
            if "odom" in pubs and s.pose is not None:
                msg = odometry_message(ts, s.t, s.pose)
                pubs["odom"].put(bytes(ts.serialize_cdr(msg, ODOMETRY)), stamp)
            msg = laser_scan_message(ts, s)
            pubs["scan"].put(bytes(ts.serialize_cdr(msg, LASER_SCAN)), stamp)
            n += 1
        return n
    finally:
        for p in pubs.values():
            p.close()
        for t in tokens:
            t.undeclare()


def run_play(args: argparse.Namespace) -> int:
    import itertools

    from dtem.mesh.session import open_session

    from .bags import log_source
    from .logs import read_scans

    options = _router_options(args)
    scans = read_scans(log_source(args.log, args.scan_topic, args.odom_topic))
    if args.limit is not None:
        scans = itertools.islice(scans, args.limit)
    session: Any = open_session(options)
    try:
        n = play(
            session,
            scans,
            scan=args.scan,
            odom=args.odom or None,
            domain=args.domain,
            node=args.node,
            rate=args.rate if args.rate > 0 else None,
            distro=args.distro,
            wait=args.wait,
        )
    finally:
        session.close()
    print(f"dtem ros2 play: {n} scans published on {args.scan}" + (
        f" and {args.odom}" if args.odom else ""))  # fmt: skip
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m dtem.tools.ros2 bridge ARGS``: the command without the CLI tree."""
    from dtem.tools.node_cmd import standalone

    return int(standalone(register, "ros2", argv))


if __name__ == "__main__":
    raise SystemExit(main())
