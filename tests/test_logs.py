"""Readers of the shared logs: counts from ../shared/data/README.md, compression,
ROBOTLASER1 / g2o lines, bad lines and files that are not logs."""

from __future__ import annotations

import bz2
import gzip
import logging
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from dtem.tools.logs import (
    LogFormatError,
    LogReadError,
    Scan,
    count_scans,
    detect_format,
    load_scans,
    read_scans,
    split_halves,
)

from dtem.core.errors import DtemError

DATA = (Path(__file__).parents[1] / ".." / "shared" / "data").resolve()
needs_data = pytest.mark.skipif(
    not DATA.is_dir(), reason=f"the shared robot logs are not at {DATA}"
)

# file, scans, beams (README table; sonar: rows of 24 sensors)
SHARED = [
    ("carmen/freiburg-079-corrected.log.gz", 4791, 360),
    ("carmen/intel-corrected.log.gz", 910, 180),
    ("carmen/aces-corrected.log.gz", 440, 180),
    ("carmen/seattle-corrected.log.gz", 241, 361),
    ("sonar/wall-following-24.csv", 5456, 24),
]


def flaser(ranges: list[float], pose: tuple[float, float, float], t: float) -> str:
    x, y, th = pose
    rs = " ".join(f"{r:g}" for r in ranges)
    return f"FLASER {len(ranges)} {rs} {x} {y} {th} {x} {y} {th} {t} pippo {t}\n"


def robotlaser(ranges: list[float], pose: tuple[float, float, float], t: float) -> str:
    x, y, th = pose
    rs = " ".join(f"{r:g}" for r in ranges)
    n = len(ranges)
    res = math.pi / (n - 1)
    # type start fov res max accuracy remission_mode, n ranges, 2 remissions,
    # laser pose, robot pose, tv rv forward side turn_axis, timestamp host logger_ts
    return (
        f"ROBOTLASER1 0 {-math.pi / 2} {math.pi} {res} 81.9 0.01 0 {n} {rs} 2 0.5 0.5 "
        f"{x} {y} {th} {x - 0.1} {y} {th} 0.3 0.0 0.5 0.3 1000000 {t} pippo {t}\n"
    )


def small_log() -> str:
    lines = ["# CARMEN Logfile\n", "PARAM robot_use_laser on nohost 0\n"]
    for k in range(5):
        lines.append(f"ODOM {k * 0.1} 0 0 0 0 0 {k + 0.5} pippo {k + 0.5}\n")
        lines.append(flaser([1.0 + k, 2.0, 3.0, 4.0], (k * 0.1, 0.0, 0.0), k + 1.0))
    return "".join(lines)


# -- the shared logs ----------------------------------------------------------------


@needs_data
@pytest.mark.parametrize(("name", "scans", "beams"), SHARED)
def test_shared_logs_parse_with_readme_counts(name: str, scans: int, beams: int) -> None:
    path = DATA / name
    got = load_scans(path)
    assert len(got) == scans
    assert count_scans(path) == scans
    assert all(s.ranges.shape == (beams,) and s.ranges.dtype == np.float64 for s in got)
    assert [s.index for s in got] == list(range(scans))
    t = np.array([s.t for s in got])
    assert np.all(np.diff(t) >= 0)
    if name.startswith("sonar"):
        assert detect_format(path) == "sonar-csv"
        assert all(s.pose is None for s in got)
        assert got[9].t == pytest.approx(1.0)  # 9 Hz, row / 9
    else:
        assert detect_format(path) == "carmen"
        assert all(s.pose is not None for s in got)
        assert got[0].angle_min == pytest.approx(-math.pi / 2)


@needs_data
def test_freiburg_first_scan_is_the_corrected_pose() -> None:
    first = next(read_scans(DATA / "carmen/freiburg-079-corrected.log.gz"))
    assert first.t == pytest.approx(0.227623)
    assert first.pose == pytest.approx((0.00123601, -0.00106807, 2.85e-05))
    assert first.max_range is None


@needs_data
def test_intel_backward_times_are_clamped_with_one_warning(
    caplog: pytest.LogCaptureFixture,
) -> None:
    with caplog.at_level(logging.WARNING, logger="dtem.tools.logs"):
        scans = load_scans(DATA / "carmen/intel-corrected.log.gz")
    assert len(scans) == 910
    assert "4 scan time(s) went backwards" in caplog.text


@needs_data
def test_orebro_without_timestamps_is_refused() -> None:
    with pytest.raises(LogFormatError, match="no timestamps"):
        load_scans(DATA / "carmen/orebro-corrected.log.gz")


# -- compression, by magic bytes ------------------------------------------------------


def test_gzip_bz2_and_zip_are_read_by_magic_bytes(tmp_path: Path) -> None:
    text = small_log().encode()
    plain = tmp_path / "plain.log"
    plain.write_bytes(text)
    gz = tmp_path / "misnamed.log"  # gzip without the .gz name
    gz.write_bytes(gzip.compress(text))
    bz = tmp_path / "log.bz2"
    bz.write_bytes(bz2.compress(text))
    zp = tmp_path / "log.zip"
    with zipfile.ZipFile(zp, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("inner/robot.log", text)
    expected = load_scans(plain)
    assert len(expected) == 5
    for path in (gz, bz, zp):
        got = load_scans(path)
        assert [s.t for s in got] == [s.t for s in expected]
        assert all(np.array_equal(a.ranges, b.ranges) for a, b in zip(got, expected, strict=True))
        assert count_scans(path) == 5


def test_zip_with_several_files_is_refused(tmp_path: Path) -> None:
    zp = tmp_path / "two.zip"
    with zipfile.ZipFile(zp, "w") as z:
        z.writestr("a.log", small_log())
        z.writestr("b.log", small_log())
    with pytest.raises(LogFormatError, match="exactly one file"):
        load_scans(zp)


def test_truncated_gzip_is_a_format_error(tmp_path: Path) -> None:
    data = gzip.compress((small_log() * 200).encode())
    path = tmp_path / "cut.log.gz"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogFormatError, match=r"truncated|decompress"):
        load_scans(path)


# -- ROBOTLASER1 and g2o ------------------------------------------------------------


def test_robotlaser1_line_gives_laser_pose_max_range_and_bearings(tmp_path: Path) -> None:
    path = tmp_path / "robot.log"
    path.write_text(robotlaser([1.0, 2.0, 3.0, 4.0, 5.0], (1.5, -2.0, 0.25), 12.5))
    (scan,) = load_scans(path)
    assert scan.t == 12.5
    assert scan.ranges.tolist() == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert scan.pose == pytest.approx((1.5, -2.0, 0.25))  # the laser pose, not the robot's
    assert scan.max_range == pytest.approx(81.9)
    assert scan.angle_min == pytest.approx(-math.pi / 2)
    assert scan.angle_max == pytest.approx(math.pi / 2)


def test_g2o_file_yields_its_robotlaser1_lines_only(tmp_path: Path) -> None:
    path = tmp_path / "graph.g2o"
    path.write_text(
        "VERTEX_SE2 0 0 0 0\n"
        + robotlaser([1.0, 1.0, 1.0], (0.0, 0.0, 0.0), 1.0)
        + "VERTEX_SE2 1 1 0 0\n"
        + "EDGE_SE2 0 1 1 0 0 500 0 0 500 0 5000\n"
        + robotlaser([2.0, 2.0, 2.0], (1.0, 0.0, 0.0), 2.0)
        + "FIX 0\n"
    )
    assert detect_format(path) == "carmen"
    scans = load_scans(path)
    assert [s.t for s in scans] == [1.0, 2.0]
    assert count_scans(path) == 2


# -- bad lines and files that are no logs ------------------------------------------


def test_bad_lines_are_skipped_and_counted(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    good = [flaser([1.0, 2.0, 3.0], (0.0, 0.0, 0.0), float(t)) for t in range(1, 4)]
    path = tmp_path / "bad.log"
    path.write_text(
        good[0]
        + "FLASER 3 1.0 2.0 0 0 0 0 0 0 1.5 pippo 1.5\n"  # too few fields
        + "FLASER 3 1.0 abc 3.0 0 0 0 0 0 0 1.6 pippo 1.6\n"  # not a number
        + "FLASER 3 1.0 nan 3.0 0 0 0 0 0 0 1.7 pippo 1.7\n"  # not finite
        + "FLASER 3 1.0 -2.0 3.0 0 0 0 0 0 0 1.8 pippo 1.8\n"  # negative range
        + good[1]
        + "garbage in the middle\n"
        + good[2]
    )
    with caplog.at_level(logging.WARNING, logger="dtem.tools.logs"):
        scans = load_scans(path)
    assert [s.t for s in scans] == [1.0, 2.0, 3.0]
    assert [s.index for s in scans] == [0, 1, 2]
    assert "bad.log:2: skipped bad line" in caplog.text
    assert "skipped 5 bad line(s) in total" in caplog.text


def test_sonar_bad_row_is_skipped_and_keeps_the_clock(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "sonar.csv"
    path.write_text(
        "S1,S2,S3,S4,OUTPUT\n"
        "1,2,3,4,Move-Forward\n"
        "1,2,x,4,Move-Forward\n"
        "1,2,3,Move-Forward\n"
        "5,6,7,8,Slight-Right-Turn\n"
    )
    with caplog.at_level(logging.WARNING, logger="dtem.tools.logs"):
        scans = load_scans(path)
    assert [s.t for s in scans] == [0.0, pytest.approx(3 / 9)]
    assert scans[1].ranges.tolist() == [5.0, 6.0, 7.0, 8.0]
    assert "skipped 2 bad line(s)" in caplog.text
    assert count_scans(path) == 4


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "binary data"),
        (b"hello world, this is a letter\n", "not a CARMEN log"),
        (b"", "empty file"),
        (b"# only a comment\n\n", "empty file"),
        (b"ODOM 0 0 0 0 0 0 1.0 pippo 1.0\n", "no FLASER or ROBOTLASER1"),
        (b"S1,S2,OUTPUT\n", "no readings"),
    ],
)
def test_files_that_are_no_logs_raise_a_typed_error(
    tmp_path: Path, content: bytes, match: str
) -> None:
    path = tmp_path / "not-a-log.log"
    path.write_bytes(content)
    with pytest.raises(LogFormatError, match=match) as info:
        load_scans(path)
    assert isinstance(info.value, DtemError)


def test_missing_file_is_a_read_error(tmp_path: Path) -> None:
    with pytest.raises(LogReadError, match="no such file") as info:
        read_scans(tmp_path / "nowhere.log")
    assert isinstance(info.value, DtemError)
    with pytest.raises(LogReadError, match="is a directory"):
        count_scans(tmp_path)


# -- halves ------------------------------------------------------------------------


@pytest.mark.parametrize("n", [360, 361, 180])
def test_split_halves_right_is_first(n: int) -> None:
    ranges = np.arange(n, dtype=np.float64)
    scan = Scan(5.0, ranges, (1.0, 2.0, 0.5), None, 7, -math.pi / 2, math.pi / 2)
    left, right = split_halves(scan)
    half = n // 2
    assert right.ranges.tolist() == list(range(half))
    assert left.ranges.tolist() == list(range(n - half, n))
    assert (left.t, left.pose, left.index) == (5.0, (1.0, 2.0, 0.5), 7)
    assert right.angle_min == pytest.approx(-math.pi / 2)
    assert left.angle_max == pytest.approx(math.pi / 2)
    assert right.angle_max is not None and right.angle_max < 0
    assert left.angle_min is not None and left.angle_min > 0
