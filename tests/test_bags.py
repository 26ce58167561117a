"""ROS bags in, as logs are: rosbag2 (.mcap, .db3) and ROS 1 .bag, written with
rosbags' own writers from a shared CARMEN log, replay and score as the log does."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from dtem.tools import bags
from dtem.tools.logs import LogFormatError, Scan, count_scans, detect_format, load_scans
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from dtem.cli import main

DATA = (Path(__file__).resolve().parents[1] / ".." / "shared" / "data").resolve()
SEATTLE = DATA / "carmen" / "seattle-corrected.log.gz"
STORAGES: dict[str, str] = {"mcap": "seattle_mcap", "sqlite3": "seattle_db3", "rosbag1": "s.bag"}

needs_data = pytest.mark.skipif(not SEATTLE.exists(), reason=f"shared data not found at {DATA}")


@pytest.fixture(scope="module")
def seattle_bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    if not SEATTLE.exists():
        pytest.skip(f"shared data not found at {DATA}")
    root = tmp_path_factory.mktemp("bags")
    scans = load_scans(SEATTLE)
    out = {}
    for storage, name in STORAGES.items():
        assert bags.write_bag(root / name, scans, storage=storage) == len(scans)  # type: ignore[arg-type]
        out[storage] = root / name
    return out


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


@needs_data
@pytest.mark.parametrize("storage", list(STORAGES))
def test_bag_scans_are_the_log_scans(seattle_bags: dict[str, Path], storage: str) -> None:
    bag = seattle_bags[storage]
    log = load_scans(SEATTLE)
    got = load_scans(bag)
    assert detect_format(bag) == ("rosbag1" if storage == "rosbag1" else "rosbag2")
    assert count_scans(bag) == len(log) == len(got)
    assert [s.t for s in got] == [s.t for s in log]  # nanosecond stamps keep the clock exactly
    for g, s in zip(got, log, strict=True):
        # a LaserScan carries float32 ranges: what the learner gets either way
        assert np.array_equal(g.ranges.astype(np.float32), s.ranges.astype(np.float32))
        assert g.pose is not None and s.pose is not None
        assert g.pose[:2] == pytest.approx(s.pose[:2], abs=1e-12)
        assert _wrap(g.pose[2] - s.pose[2]) == pytest.approx(0.0, abs=1e-12)
        assert g.angle_min == pytest.approx(-math.pi / 2, abs=1e-6)
        assert g.angle_max == pytest.approx(math.pi / 2, abs=1e-6)


def _events(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _same_events(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> None:
    assert len(a) == len(b) > 100
    for x, y in zip(a, b, strict=True):
        # poses come back through a quaternion: equal up to rounding and a turn
        px, py = x.pop("pose"), y.pop("pose")
        assert px[:2] == pytest.approx(py[:2], abs=1e-12)
        assert _wrap(px[2] - py[2]) == pytest.approx(0.0, abs=1e-12)
        for h in (*x["hypotheses"], *y["hypotheses"]):
            h.pop("pose")
        assert x == y


@pytest.mark.slow
@needs_data
def test_replay_and_eval_of_bags_match_the_log(
    seattle_bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ref = tmp_path / "log.jsonl"
    assert main(["replay", str(SEATTLE), "--out", str(ref)]) == 0
    log_stats = capsys.readouterr().out.splitlines()[0]
    assert main(["eval", str(SEATTLE), "--events", str(ref), "--json"]) == 0
    ref_scores = json.loads(capsys.readouterr().out)["results"]
    for storage, bag in seattle_bags.items():
        out = tmp_path / f"{storage}.jsonl"
        assert main(["replay", str(bag), "--out", str(out), "--scan-topic", "/scan"]) == 0
        assert capsys.readouterr().out.splitlines()[0] == log_stats  # receptors, edges, …
        _same_events(_events(out), _events(ref))
        assert main(["eval", str(bag), "--events", str(out), "--json"]) == 0
        scores = json.loads(capsys.readouterr().out)["results"]
        assert [s["name"] for s in scores] == [s["name"] for s in ref_scores]
        for s, r in zip(scores, ref_scores, strict=True):
            for k, v in r.items():
                if isinstance(v, float) and s["name"].startswith("dtem"):
                    assert s[k] == pytest.approx(v, abs=1e-12, nan_ok=True), (storage, k)
                elif isinstance(v, float):
                    # the baselines see float32 ranges from a LaserScan
                    assert s[k] == pytest.approx(v, abs=1e-3, nan_ok=True), (storage, k)
                else:
                    assert s[k] == v, (storage, k)


@needs_data
def test_a_file_of_a_bag_and_a_lone_file_read_alike(
    seattle_bags: dict[str, Path], tmp_path: Path
) -> None:
    want = [s.t for s in load_scans(SEATTLE)]
    for storage, suffix in (("mcap", ".mcap"), ("sqlite3", ".db3")):
        (inner,) = seattle_bags[storage].glob(f"*{suffix}")
        lone = tmp_path / f"lone{suffix}"
        shutil.copy(inner, lone)
        for path in (inner, lone):
            got = load_scans(path)
            assert [s.t for s in got] == want
            assert all(s.pose is not None for s in got)


@needs_data
def test_missing_topics_list_the_bag_topics(
    seattle_bags: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    bag = seattle_bags["mcap"]
    with pytest.raises(bags.BagTopicError, match="/odom") as info:
        load_scans(bags.BagLog(bag, scan_topic="/front_scan"))
    assert info.value.topics == {"/scan": bags.LASER_SCAN, "/odom": bags.ODOMETRY}
    with pytest.raises(bags.BagTopicError, match=r"/odom is nav_msgs/msg/Odometry, not"):
        load_scans(bags.BagLog(bag, scan_topic="/odom"))
    with pytest.raises(bags.BagTopicError, match="no topic /wheel_odom"):
        load_scans(bags.BagLog(bag, odom_topic="/wheel_odom"))
    assert main(["replay", str(bag), "--scan-topic", "/front_scan"]) == 2
    err = capsys.readouterr().err
    assert "no topic /front_scan" in err and "/scan (sensor_msgs/msg/LaserScan)" in err
    assert main(["replay", str(SEATTLE), "--scan-topic", "/scan"]) == 2
    assert "for ROS bags" in capsys.readouterr().err


def _stamp(ts: Any, t: float, frame: str) -> Any:
    sec, ns = bags.time_stamp(t)
    return ts.types["std_msgs/msg/Header"](
        stamp=ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns), frame_id=frame
    )


def _tf(ts: Any, t: float, parent: str, child: str, x: float, y: float, yaw: float) -> Any:
    types = ts.types
    return types["geometry_msgs/msg/TransformStamped"](
        header=_stamp(ts, t, parent),
        child_frame_id=child,
        transform=types["geometry_msgs/msg/Transform"](
            translation=types["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0),
            rotation=types["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
            ),
        ),
    )


def _laser(
    ts: Any, t: float, ranges: list[float], a0: float, inc: float, lo: float, hi: float
) -> Any:
    return ts.types[bags.LASER_SCAN](
        header=_stamp(ts, t, "laser"),
        angle_min=a0,
        angle_max=a0 + (len(ranges) - 1) * inc,
        angle_increment=inc,
        time_increment=0.0,
        scan_time=0.0,
        range_min=lo,
        range_max=hi,
        ranges=np.array(ranges, dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32),
    )


def test_laser_scan_conventions_and_tf_poses(tmp_path: Path) -> None:
    """REP 117 ranges, a clockwise sensor, odd beam counts, and poses from /tf."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    path = tmp_path / "tf_bag"
    inf, nan = math.inf, math.nan
    with Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        scan = w.add_connection("/scan", bags.LASER_SCAN, typestore=ts)
        tf = w.add_connection("/tf", bags.TF, typestore=ts)
        static = w.add_connection("/tf_static", bags.TF, typestore=ts)
        tfm = ts.types[bags.TF]
        # the laser sits 0.5 m ahead of the base, turned a quarter left
        w.write(
            static,
            1,
            ts.serialize_cdr(
                tfm(transforms=[_tf(ts, 0.0, "base_link", "laser", 0.5, 0.0, math.pi / 2)]), bags.TF
            ),
        )
        for k, t in enumerate((10.0, 11.0)):
            ns = int(t * 1e9)
            w.write(
                tf,
                ns,
                ts.serialize_cdr(
                    tfm(
                        transforms=[
                            _tf(ts, t, "map", "odom", 1.0, 0.0, 0.0),
                            _tf(ts, t, "odom", "base_link", 2.0 * k, 0.0, 0.0),
                        ]
                    ),
                    bags.TF,
                ),
            )
        # 5 beams: +inf, -inf, NaN, below range_min, above range_max
        w.write(
            scan,
            int(10.5e9),
            ts.serialize_cdr(
                _laser(ts, 10.5, [inf, -inf, nan, 0.01, 50.0], -1.0, 0.5, 0.1, 30.0),
                bags.LASER_SCAN,
            ),
        )
        # a clockwise sensor of 3 beams, 0 in its stamp: the recorder's time is used
        msg = _laser(ts, 0.0, [1.0, 2.0, 3.0], 1.0, -0.5, 0.0, 10.0)
        w.write(scan, int(11.0e9), ts.serialize_cdr(msg, bags.LASER_SCAN))
    first, second = load_scans(path)
    assert first.ranges.tolist() == [30.0, 0.10000000149011612, 30.0, 30.0, 30.0]
    assert (first.angle_min, first.angle_max, first.max_range) == (-1.0, 1.0, 30.0)
    assert second.ranges.tolist() == [3.0, 2.0, 1.0]
    assert (second.angle_min, second.angle_max, second.t) == (0.0, 1.0, 11.0)
    # laser in map: map→odom (1, 0) ∘ odom→base (x, 0) ∘ base→laser (0.5, 0, 90°)
    assert first.pose == pytest.approx((1.0 + 1.0 + 0.5, 0.0, math.pi / 2))
    assert second.pose == pytest.approx((1.0 + 2.0 + 0.5, 0.0, math.pi / 2))


def test_not_a_bag_and_a_bag_without_scans(tmp_path: Path) -> None:
    fake = tmp_path / "x.mcap"
    fake.write_bytes(b"\x89MCAP0\r\nnot really")
    with pytest.raises(bags.BagError, match="cannot read bag"):
        load_scans(fake)
    ts = get_typestore(Stores.ROS2_JAZZY)
    empty = tmp_path / "odom_only"
    with Writer2(empty, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        w.add_connection("/odom", bags.ODOMETRY, typestore=ts)
    with pytest.raises(LogFormatError, match=r"no sensor_msgs/msg/LaserScan topics"):
        load_scans(empty)


def test_scans_without_pose_topic_have_no_pose(tmp_path: Path) -> None:
    scans = [Scan(1.0 + k, np.full(7, 2.0 + k), None, 8.0, k) for k in range(3)]
    path = tmp_path / "p.bag"
    assert bags.write_bag(path, scans, storage="rosbag1") == 3
    got = load_scans(path)
    assert [s.pose for s in got] == [None] * 3
    assert [s.ranges.tolist() for s in got] == [[2.0 + k] * 7 for k in range(3)]
    assert [s.max_range for s in got] == [8.0] * 3
