"""ROS 2 over rmw_zenoh without ROS: the wire names of rmw_zenoh's design.md, and a
pure-Python Zenoh "robot" publishing CDR LaserScans of a real log through
``dtem ros2 bridge`` to a mapper node, which learns the map the log replay learns."""

from __future__ import annotations

import json
import math
import queue
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
from dtem.tools import bags, ros2
from dtem.tools.logs import load_scans
from dtem.tools.replay import replay
from rosbags.typesys import Stores, get_typestore

from dtem import wire as w
from dtem.mesh import keys

DATA = (Path(__file__).resolve().parents[1] / ".." / "shared" / "data").resolve()
SEATTLE = DATA / "carmen" / "seattle-corrected.log.gz"

# ros2/rmw_zenoh docs/design.md, "Topic and Service name mapping" and "Graph Cache"
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
DESIGN_TOPIC = f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
DESIGN_NS_TOPIC = f"0/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
DESIGN_NODE = "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
DESIGN_PUB = (
    "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
    f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,7:,:,:,,"
)
DESIGN_SUB = (
    "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
    f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,10:,:,:,,"
)


def test_names_are_those_of_rmw_zenoh_design() -> None:
    # rosbags' RIHS01 of std_msgs/msg/String is the one rmw_zenoh documents
    assert ros2.type_hash("std_msgs/msg/String") == STRING_HASH
    assert ros2.topic_key(0, "/chatter", "std_msgs/msg/String", STRING_HASH) == DESIGN_TOPIC
    assert ros2.topic_key(0, "robot1/chatter", "std_msgs/msg/String", STRING_HASH) == (
        DESIGN_NS_TOPIC
    )
    assert ros2.node_token(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "listener") == DESIGN_NODE
    zid = "8b20917502ee955ac4476e0266340d5c"
    got = ros2.entity_token(
        2, zid, 0, 10, "MP", "talker", "/chatter", "std_msgs/msg/String", STRING_HASH,
        qos="::,7:,:,:,,",
    )  # fmt: skip
    assert got == DESIGN_PUB
    got = ros2.entity_token(
        2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, 10, "MS", "listener", "chatter",
        "std_msgs/msg/String", STRING_HASH,
    )  # fmt: skip
    assert got == DESIGN_SUB
    assert ros2.type_hash("sensor_msgs/msg/LaserScan", "humble") == "TypeHashNotSupported"
    for bad in ("/a//b", "", "/x y", "/sc*n"):
        with pytest.raises(ros2.Ros2Error):
            ros2.topic_key(0, bad, "std_msgs/msg/String", STRING_HASH)
    with pytest.raises(ros2.Ros2Error):
        ros2.dds_type_name("std_msgs/String")


def test_attachment_layout() -> None:
    gid = bytes(range(16))
    data = ros2.attachment(3, 1_700_000_000_123_456_789, gid)
    # int64 seq, int64 source time, length byte, 16-byte GID (design.md "Publishers")
    assert len(data) == 33 and data[16] == 16 and data[17:] == gid
    assert ros2.parse_attachment(data) == (3, 1_700_000_000_123_456_789, gid)
    with pytest.raises(ros2.Ros2Error):
        ros2.parse_attachment(data[:20])


def test_pose_covariance_is_the_weighted_spread() -> None:
    ts = ros2.typestore()
    hyps = [
        w.HypothesisEntry(id=0, seq_id=0, activity=0.75, pose=(1.0, 2.0, 0.0)),
        w.HypothesisEntry(id=1, seq_id=0, activity=0.25, pose=(3.0, 2.0, math.pi / 2)),
        w.HypothesisEntry(id=2, seq_id=0, activity=0.5, pose=None),
    ]
    msg = ros2.pose_message(ts, 12.5, "odom", hyps)
    assert msg is not None
    assert (msg.pose.pose.position.x, msg.pose.pose.position.y) == (1.0, 2.0)
    cov = msg.pose.covariance.reshape(6, 6)
    assert cov[0, 0] == pytest.approx(0.25 * 4.0)  # weights 0.75 and 0.25 of dx 0 and 2
    assert cov[5, 5] == pytest.approx(0.25 * (math.pi / 2) ** 2)
    assert cov[0, 5] == cov[5, 0] == pytest.approx(0.25 * 2.0 * math.pi / 2)
    assert cov[1, 1] == 0.0 and (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 5e8)
    assert ros2.pose_message(ts, 1.0, "odom", [hyps[2]]) is None
    # what goes on the wire decodes again
    raw = ts.serialize_cdr(msg, ros2.POSE_TYPE)
    assert ts.deserialize_cdr(raw, ros2.POSE_TYPE).pose.pose.position.x == 1.0


def _strip_poses(j: dict[str, Any]) -> tuple[dict[str, Any], list[Any]]:
    poses = [r.pop("pose") for r in j["receptors"]]
    return j, poses


@pytest.mark.slow
@pytest.mark.mesh
@pytest.mark.timeout(300)
def test_a_zenoh_robot_publishing_cdr_scans_builds_the_replay_map(mesh) -> None:  # type: ignore[no-untyped-def]
    if not SEATTLE.exists():
        pytest.skip(f"shared data not found at {DATA}")
    scans = load_scans(SEATTLE)
    ts = get_typestore(Stores.ROS2_JAZZY)
    scan_hash, odom_hash = (ts.hash_rihs01(t) for t in (bags.LASER_SCAN, bags.ODOMETRY))
    pose_hash = ts.hash_rihs01(ros2.POSE_TYPE)
    session = mesh.transport.session
    lv = session.liveliness()

    # the ROS graph as the bridge shows it, and the topics it publishes back
    graph: queue.SimpleQueue[tuple[str, bool]] = queue.SimpleQueue()
    watch = lv.declare_subscriber(
        "@ros2_lv/0/**",
        lambda s: graph.put((str(s.key_expr), s.kind == zenoh.SampleKind.PUT)),
        history=True,
    )
    out: queue.SimpleQueue[tuple[str, bytes, bytes | None]] = queue.SimpleQueue()

    def on_ros(s: Any) -> None:
        att = None if s.attachment is None else s.attachment.to_bytes()
        out.put((str(s.key_expr), s.payload.to_bytes(), att))

    pose_key = f"0/dtem/pose/geometry_msgs::msg::dds_::PoseWithCovarianceStamped_/{pose_hash}"
    act_key = f"0/dtem/activity/std_msgs::msg::dds_::String_/{STRING_HASH}"
    ros_subs = [session.declare_subscriber(k, on_ros) for k in (pose_key, act_key)]
    lists: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    dtem_sub = session.declare_subscriber(
        keys.activity(mesh.name, "laser"), lambda s: lists.put(s.payload.to_bytes())
    )
    progress: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    prog_sub = session.declare_subscriber(
        keys.progress(mesh.name, "laser"), lambda s: progress.put(s.payload.to_bytes())
    )
    try:
        mesh.node("laser", "--snapshot-every", "0", "--no-restore")
        bridge = mesh._spawn(
            "dtem.tools.ros2",
            ["bridge", "--mesh", mesh.name, "--scan", "/scan", "--odom", "/odom"],
            "bridge",
        )
        # the robot: a publisher token and a publisher per topic, as rmw_zenoh makes them
        zid = str(session.zid())
        tokens = [lv.declare_token(ros2.node_token(0, zid, 0, "robot"))]
        pubs = {}
        for eid, (topic, msgtype, h) in enumerate(
            (("scan", bags.LASER_SCAN, scan_hash), ("odom", bags.ODOMETRY, odom_hash)), 1
        ):
            dds = ros2.dds_type_name(msgtype)
            tokens.append(
                lv.declare_token(
                    f"@ros2_lv/0/{zid}/0/{eid}/MP/%/%/robot/%{topic}/{dds}/{h}/::,10:,:,:,,"
                )
            )
            pubs[topic] = session.declare_publisher(
                f"0/{topic}/{dds}/{h}", congestion_control=zenoh.CongestionControl.BLOCK
            )
        # wait for the bridge's subscription and publisher tokens (discovery, no sleep)
        seen: set[str] = set()
        deadline = time.monotonic() + 60
        while not {"MS/%/%/dtem/%scan", "MP/%/%/dtem/%dtem%pose"} <= seen:
            key, alive = graph.get(timeout=max(deadline - time.monotonic(), 0.01))
            if alive:
                parts = key.split("/")
                if len(parts) >= 13:
                    seen.add("/".join(parts[5:10]))
                    if parts[5] == "MP" and parts[9] == "%dtem%pose":
                        assert parts[10:12] == [
                            "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_",
                            pose_hash,
                        ]

        # a scan with a wrong type hash is dropped and counted, not mapped
        bad = session.declare_publisher(
            f"0/scan/{ros2.dds_type_name(bags.LASER_SCAN)}/RIHS01_{'0' * 64}"
        )
        bad.put(bytes(ts.serialize_cdr(bags.laser_scan_message(ts, scans[0]), bags.LASER_SCAN)))
        pubs["scan"].put(b"\x00\x01\x00\x00 not a LaserScan")  # and so is one that is no CDR
        for seq, s in enumerate(scans):
            stamp = round(s.t * 1e9)
            odom = bags.odometry_message(ts, s.t, s.pose)  # type: ignore[arg-type]
            pubs["odom"].put(
                bytes(ts.serialize_cdr(odom, bags.ODOMETRY)),
                attachment=ros2.attachment(seq, stamp, bytes(16)),
            )
            msg = bags.laser_scan_message(ts, s)
            pubs["scan"].put(
                bytes(ts.serialize_cdr(msg, bags.LASER_SCAN)),
                attachment=ros2.attachment(seq, stamp, bytes(16)),
            )
        # the node's progress tells when it has them all
        done = 0
        deadline = time.monotonic() + 120
        while done < len(scans):
            p = w.decode(
                progress.get(timeout=max(deadline - time.monotonic(), 0.01)), (w.Progress,)
            )
            done = p.samples

        (reply,) = mesh.transport.get(keys.live_map(mesh.name, "laser") + "?format=json")
        live, live_poses = _strip_poses(json.loads(reply.payload))
        learners, _ = replay(SEATTLE, modalities=["laser"])
        ref, ref_poses = _strip_poses(learners["laser"].to_json())
        assert live == ref and ref["stats"]["receptors"] > 50
        for a, b in zip(live_poses, ref_poses, strict=True):
            assert a[:2] == pytest.approx(b[:2], abs=1e-9)
            assert math.cos(a[2] - b[2]) == pytest.approx(1.0, abs=1e-12)

        # what came back: poses and activity lists, decoded with rosbags
        n_lists = ref["stats"]["events"]
        got: dict[str, list[tuple[bytes, bytes | None]]] = {pose_key: [], act_key: []}
        deadline = time.monotonic() + 60
        while len(got[act_key]) < n_lists:
            key, payload, att = out.get(timeout=max(deadline - time.monotonic(), 0.01))
            got[key].append((payload, att))
        sent = [w.decode(lists.get(timeout=10), (w.ActivityList,)) for _ in range(n_lists)]
        texts = [
            json.loads(ts.deserialize_cdr(p, ros2.ACTIVITY_TYPE).data) for p, _ in got[act_key]
        ]
        assert [t["t"] for t in texts] == [lst.t for lst in sent]
        with_pose = [lst for lst in sent if lst.hypotheses and lst.hypotheses[0].pose is not None]
        while len(got[pose_key]) < len(with_pose):
            key, payload, att = out.get(timeout=max(deadline - time.monotonic(), 0.01))
            got[key].append((payload, att))
        assert len(with_pose) > 100
        for (payload, att), lst in zip(got[pose_key], with_pose, strict=True):
            msg = ts.deserialize_cdr(payload, ros2.POSE_TYPE)
            top = lst.hypotheses[0].pose
            assert (msg.pose.pose.position.x, msg.pose.pose.position.y) == top[:2]
            assert bags.stamp_seconds(msg.header.stamp) == pytest.approx(lst.t, abs=1e-9)
            assert msg.header.frame_id == "odom"
            assert att is not None and len(ros2.parse_attachment(att)[2]) == 16

        assert mesh.stop(bridge) == 0
        log = mesh.log_of(bridge)
        assert "dtem ros2 bridge: stopped;" in log
        assert f"samples {len(scans)}" in log and f", scans {len(scans)}" in log
        assert "rejected:bad_cdr 1" in log and "rejected:type_hash 1" in log
        assert "/scan is published by node robot" in log
    finally:
        for h in [watch, dtem_sub, prog_sub, *ros_subs]:
            h.undeclare()


@pytest.mark.mesh
@pytest.mark.timeout(120)
def test_play_publishes_a_bag_as_a_robot_would(mesh, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from dtem.cli import main

    if not SEATTLE.exists():
        pytest.skip(f"shared data not found at {DATA}")
    scans = load_scans(SEATTLE)[:20]
    bag = tmp_path / "s.bag"
    bags.write_bag(bag, scans, storage="rosbag1")
    ts = get_typestore(Stores.ROS2_JAZZY)
    got: queue.SimpleQueue[tuple[str, bytes, bytes]] = queue.SimpleQueue()
    session = mesh.transport.session
    scan_key = f"0/scan/sensor_msgs::msg::dds_::LaserScan_/{ts.hash_rihs01(bags.LASER_SCAN)}"
    odom_key = f"0/odom/nav_msgs::msg::dds_::Odometry_/{ts.hash_rihs01(bags.ODOMETRY)}"
    subs = [
        session.declare_subscriber(
            k, lambda s: got.put((str(s.key_expr), s.payload.to_bytes(), s.attachment.to_bytes()))
        )
        for k in (scan_key, odom_key)
    ]
    try:
        argv = ["ros2", "play", str(bag), "--rate", "0", "--connect", mesh.endpoint]
        assert main(argv) == 0
        msgs = [got.get(timeout=10) for _ in range(2 * len(scans))]
    finally:
        for h in subs:
            h.undeclare()
    received = [m for m in msgs if m[0] == scan_key]
    assert len(received) == len(scans)
    for k, ((_, payload, att), s) in enumerate(zip(received, scans, strict=True)):
        msg = ts.deserialize_cdr(payload, bags.LASER_SCAN)
        assert bags.stamp_seconds(msg.header.stamp) == s.t
        assert msg.ranges.tolist() == s.ranges.astype("float32").tolist()
        seq, stamp, gid = ros2.parse_attachment(att)
        assert (seq, stamp, len(gid)) == (k + 1, round(s.t * 1e9), 16)
    odoms = [ts.deserialize_cdr(p, bags.ODOMETRY) for k, p, _ in msgs if k == odom_key]
    assert [o.pose.pose.position.x for o in odoms] == [s.pose[0] for s in scans]  # type: ignore[index]
