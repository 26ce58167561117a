"""Readers of the shared robot logs: every reader is a generator of :class:`Scan`.

Formats (detected from the content, not the file name):

- **CARMEN logs** — ``FLASER`` lines (front laser; the pose is the laser's
  corrected pose) and ``ROBOTLASER1`` lines (the pose is the laser pose,
  ``laser_x laser_y laser_theta``). Every other message (``ODOM``, ``PARAM``,
  ``NEFF``, ``RLASER``, …) is ignored. **g2o files** are read the same way:
  their ``ROBOTLASER1`` lines are scans, their ``VERTEX_*``/``EDGE_*`` lines
  are ignored.
- **Sonar CSV** — a header ``S1,…,Sn[,OUTPUT]`` then one row of ``n`` ranges
  per reading, in time order. There are no timestamps: ``t = row / rate``
  (9 Hz for the UCI wall-following data), and no pose.

Files may be plain, gzip, bzip2, xz or a zip holding one file; compression is
recognised by its magic bytes.

- **ROS bags** — rosbag2 (``.mcap``, ``.db3``, or their directory) and ROS 1
  ``.bag``: their LaserScans, read by :mod:`dtem.tools.bags` (which also says
  how to choose topics: pass a :class:`dtem.tools.bags.BagLog` as the path).

Bearings follow CARMEN: the first beam is the rightmost, bearings grow
counter-clockwise; ``FLASER`` beams span -90° … +90° (``angle_min`` /
``angle_max``). Sonar S1 faces forward, the others follow 15° apart around the
ring (the UCI description).

Errors::

    DtemError
    └── LogError                 base of the errors of this module
        ├── LogReadError         the file is missing or unreadable (also an OSError)
        └── LogFormatError       the file is not a log this module reads, or it
                                 cannot be used (no scans, no timestamps)

A bad line inside a good log (wrong field count, a number that does not parse,
a NaN or negative range) is skipped, counted and reported through
:mod:`logging` (the first few with their line number, then one summary). Scan
times that go backwards (intel has four, by up to 0.86 s) are clamped to the
previous scan's time, also with a summary warning, so that every reader yields
a non-decreasing clock.
"""

from __future__ import annotations

import bz2
import gzip
import io
import logging
import lzma
import math
import os
import re
import zipfile
from collections.abc import Iterable, Iterator
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Literal, cast

import numpy as np

from dtem.core.errors import DtemError
from dtem.core.types import Pose

__all__ = [
    "SONAR_RATE",
    "LogError",
    "LogFormat",
    "LogFormatError",
    "LogReadError",
    "Scan",
    "count_scans",
    "detect_format",
    "load_scans",
    "read_carmen",
    "read_scans",
    "read_sonar_csv",
    "split_halves",
]

logger = logging.getLogger(__name__)

LogFormat = Literal["carmen", "sonar-csv", "rosbag2", "rosbag1"]

SONAR_RATE = 9.0
"""Readings per second of the UCI wall-following sonar data (its README)."""

_MAX_REPORTED = 5  # bad lines reported one by one; the rest only in the summary
_SNIFF_BYTES = 65536
_MESSAGE = re.compile(r"[A-Z][A-Z0-9_]*\Z")
_SONAR_HEADER = re.compile(r"S1(,S\d+)*(,[A-Za-z_]\w*)?\Z")


class LogError(DtemError):  # type: ignore[misc, unused-ignore]  # mypy may not see dtem
    """Base of the errors of the log readers."""


class LogReadError(LogError, OSError):
    """The log file is missing or cannot be read."""


class LogFormatError(LogError, ValueError):
    """The file is not a log this module reads, or it cannot be used as one."""


@dataclass(frozen=True, slots=True, eq=False, repr=False)
class Scan:
    """One range reading of a log.

    ``t`` is the log's clock in seconds; ``ranges`` is ``float64`` of shape
    ``(n,)`` in metres, first beam rightmost; ``pose`` is ``(x, y, θ)`` (metres,
    radians) where the log has one (for evaluation and display only, never for
    mapping); ``max_range`` is the sensor's maximum where the format states it
    (``ROBOTLASER1``), else ``None``; ``index`` is the scan's position among the
    scans of its log, from 0; ``angle_min`` / ``angle_max`` are the bearings of
    the first and last beam (radians) where known. Scans compare by identity
    (they hold an array).
    """

    t: float
    ranges: np.ndarray
    pose: Pose | None
    max_range: float | None
    index: int
    angle_min: float | None = None
    angle_max: float | None = None

    def __repr__(self) -> str:
        return (
            f"Scan(t={self.t!r}, {self.ranges.shape[0]} ranges, pose={self.pose!r}, "
            f"index={self.index})"
        )


# -- opening -----------------------------------------------------------------------


def _open_binary(path: Path, stack: ExitStack) -> IO[bytes]:
    """Open ``path`` for reading, decompressing by magic bytes; ``stack`` closes all."""
    try:
        raw: IO[bytes] = stack.enter_context(open(path, "rb"))  # noqa: SIM115
    except OSError as exc:
        raise LogReadError(f"{path}: cannot open log: {exc.strerror or exc}") from exc
    magic = raw.read(6)
    raw.seek(0)
    if magic.startswith(b"\x1f\x8b"):
        return cast(IO[bytes], stack.enter_context(gzip.GzipFile(fileobj=raw, mode="rb")))
    if magic.startswith(b"BZh"):
        return cast(IO[bytes], stack.enter_context(bz2.BZ2File(raw, mode="rb")))
    if magic.startswith(b"\xfd7zXZ\x00"):
        return cast(IO[bytes], stack.enter_context(lzma.LZMAFile(raw, mode="rb")))
    if magic.startswith(b"PK\x03\x04"):
        return _open_zip_member(path, raw, stack)
    return raw


def _open_zip_member(path: Path, raw: IO[bytes], stack: ExitStack) -> IO[bytes]:
    try:
        archive = stack.enter_context(zipfile.ZipFile(raw))
    except zipfile.BadZipFile as exc:
        raise LogFormatError(f"{path}: damaged zip archive: {exc}") from exc
    members = [
        info
        for info in archive.infolist()
        if not info.is_dir() and not info.filename.startswith("__MACOSX/")
    ]
    if len(members) != 1:
        names = ", ".join(m.filename for m in members[:5]) or "nothing"
        raise LogFormatError(f"{path}: a zip log must hold exactly one file, it holds {names}")
    return stack.enter_context(archive.open(members[0]))


def _read_text_lines(path: Path) -> Iterator[str]:
    """Lines of the (decompressed) file, decoded leniently."""
    with ExitStack() as stack:
        binary = _open_binary(path, stack)
        try:
            head = binary.read(_SNIFF_BYTES)
        except (OSError, EOFError, zipfile.BadZipFile, lzma.LZMAError) as exc:
            raise LogFormatError(f"{path}: cannot decompress: {exc}") from exc
        if b"\x00" in head:
            raise LogFormatError(f"{path}: binary data, not a CARMEN log, g2o file or sonar CSV")
        stream = io.BufferedReader(_Prefixed(head, binary))
        text = stack.enter_context(
            io.TextIOWrapper(stream, encoding="utf-8", errors="replace", newline=None)
        )
        try:
            yield from text
        except (OSError, EOFError, zipfile.BadZipFile, lzma.LZMAError) as exc:
            raise LogFormatError(f"{path}: truncated or damaged compressed data: {exc}") from exc


class _Prefixed(io.RawIOBase):
    """A raw stream that first returns ``head``, then the rest of ``tail``."""

    def __init__(self, head: bytes, tail: IO[bytes]) -> None:
        self._head = memoryview(head)
        self._tail = tail

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: memoryview) -> int:  # type: ignore[override]
        if self._head:
            n = min(len(buffer), len(self._head))
            buffer[:n] = self._head[:n]
            self._head = self._head[n:]
            return n
        data = self._tail.read(len(buffer))
        buffer[: len(data)] = data
        return len(data)


def _as_path(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    if not p.is_file():
        why = "is a directory" if p.is_dir() else "no such file"
        raise LogReadError(f"{p}: cannot open log: {why}")
    return p


# -- detection -------------------------------------------------------------------


def _classify(line: str) -> LogFormat | None:
    """The format a first meaningful line announces, or None if it is not one."""
    stripped = line.strip()
    if _SONAR_HEADER.match(stripped.replace(" ", "")):
        return "sonar-csv"
    first = stripped.split(maxsplit=1)[0]
    if _MESSAGE.match(first):
        return "carmen"
    return None


def detect_format(path: str | os.PathLike[str]) -> LogFormat:
    """Tell which reader ``path`` needs, from its first meaningful line.

    Returns
    -------
    ``"carmen"`` (CARMEN log or g2o file), ``"sonar-csv"``, or ``"rosbag2"`` /
    ``"rosbag1"`` (a ROS bag, :mod:`dtem.tools.bags`).

    Raises
    ------
    LogReadError
        The file is missing or unreadable.
    LogFormatError
        The file is none of the formats this module reads.
    """
    bag = _bag_kind(path)
    if bag is not None:
        return bag
    p = _as_path(path)
    for line in _read_text_lines(p):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        kind = _classify(stripped)
        if kind is None:
            shown = stripped[:60] + ("…" if len(stripped) > 60 else "")
            raise LogFormatError(
                f"{p}: not a CARMEN log, g2o file or sonar CSV (first line: {shown!r})"
            )
        return kind
    raise LogFormatError(f"{p}: empty file, not a log")


def _bag_kind(path: str | os.PathLike[str]) -> Literal["rosbag2", "rosbag1"] | None:
    from .bags import bag_kind  # rosbags is imported only when a bag is read

    return bag_kind(path)


# -- CARMEN / g2o ------------------------------------------------------------------


class _BadLines:
    """Counts skipped lines, reports the first few and a summary."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.count = 0

    def skip(self, lineno: int, why: str) -> None:
        self.count += 1
        if self.count <= _MAX_REPORTED:
            logger.warning("%s:%d: skipped bad line: %s", self.path, lineno, why)

    def summary(self) -> None:
        if self.count:
            logger.warning("%s: skipped %d bad line(s) in total", self.path, self.count)


class _Clock:
    """Keeps the yielded clock non-decreasing and counts the repairs."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.last = -math.inf
        self.clamped = 0
        self.worst = 0.0

    def __call__(self, t: float) -> float:
        if t < self.last:
            self.clamped += 1
            self.worst = max(self.worst, self.last - t)
            return self.last
        self.last = t
        return t

    def summary(self) -> None:
        if self.clamped:
            logger.warning(
                "%s: %d scan time(s) went backwards (by up to %.3f s); "
                "each was given the previous scan's time",
                self.path,
                self.clamped,
                self.worst,
            )


def _floats(tokens: list[str]) -> np.ndarray:
    values = np.array([float(tok) for tok in tokens], dtype=np.float64)
    if not np.all(np.isfinite(values)):
        raise ValueError("a value is not finite")
    return values


def _check_ranges(ranges: np.ndarray) -> None:
    if ranges.size == 0:
        raise ValueError("no readings")
    if np.any(ranges < 0.0):
        raise ValueError("a range is negative")


_FLASER_SPAN = (-math.pi / 2, math.pi / 2)
_Parsed = tuple[float, np.ndarray, Pose, float | None, tuple[float, float]]


def _parse_flaser(tokens: list[str]) -> _Parsed:
    n = int(tokens[1])
    # n readings, x y θ, odom x y θ, timestamp [host logger_timestamp]
    if n <= 0 or not n + 9 <= len(tokens) <= n + 11:
        raise ValueError(f"{len(tokens)} fields for {n} readings")
    ranges = _floats(tokens[2 : 2 + n])
    _check_ranges(ranges)
    x, y, th, _, _, _, t = _floats(tokens[2 + n : 9 + n])
    return float(t), ranges, (float(x), float(y), float(th)), None, _FLASER_SPAN


def _parse_robotlaser(tokens: list[str]) -> _Parsed:
    start, _fov, res, max_range = (float(tok) for tok in tokens[2:6])
    n = int(tokens[8])
    if n <= 0 or len(tokens) < 10 + n:
        raise ValueError(f"{len(tokens)} fields for {n} readings")
    ranges = _floats(tokens[9 : 9 + n])
    _check_ranges(ranges)
    m = int(tokens[9 + n])
    tail = 10 + n + m
    # laser x y θ, robot x y θ, tv rv, forward/side safety, turn axis, timestamp, host, logger ts
    if m < 0 or len(tokens) != tail + 14:
        raise ValueError(f"{len(tokens)} fields for {n} readings and {m} remissions")
    x, y, th = _floats(tokens[tail : tail + 3])
    (t,) = _floats(tokens[tail + 11 : tail + 12])
    if not (math.isfinite(start) and math.isfinite(res) and math.isfinite(max_range)):
        raise ValueError("laser geometry is not finite")
    span = (start, start + (n - 1) * res)
    return float(t), ranges, (float(x), float(y), float(th)), max_range, span


_PARSERS = {"FLASER": _parse_flaser, "ROBOTLASER1": _parse_robotlaser}


def _carmen_scans(path: Path, lines: Iterable[str]) -> Iterator[Scan]:
    bad = _BadLines(path)
    clock = _Clock(path)
    index = 0
    zero_times = 0
    for lineno, line in enumerate(lines, start=1):
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        parser = _PARSERS.get(tokens[0])
        if parser is None:
            if not _MESSAGE.match(tokens[0]):
                bad.skip(lineno, f"unknown message {tokens[0][:20]!r}")
            continue
        try:
            t, ranges, pose, max_range, (a0, a1) = parser(tokens)
        except (ValueError, IndexError) as exc:
            bad.skip(lineno, f"{tokens[0]}: {exc}")
            continue
        if t == 0.0:
            zero_times += 1
            if zero_times >= 2:
                raise LogFormatError(
                    f"{path}: the scans carry no timestamps (a second scan at time 0, "
                    f"line {lineno}); a temporal map needs the log's clock"
                )
        yield Scan(clock(t), ranges, pose, max_range, index, a0, a1)
        index += 1
    bad.summary()
    clock.summary()
    if index == 0:
        raise LogFormatError(f"{path}: no FLASER or ROBOTLASER1 scans in this log")


def read_carmen(path: str | os.PathLike[str]) -> Iterator[Scan]:
    """Scans of a CARMEN log or g2o file (``FLASER`` and ``ROBOTLASER1`` lines).

    Yields
    ------
    Scan
        In file order, with a non-decreasing ``t`` (the log's ``timestamp``
        field), the corrected pose, ``ranges`` of shape ``(n,)``.

    Raises
    ------
    LogReadError
        The file is missing or unreadable.
    LogFormatError
        No scan line at all, or the scans have no timestamps (all 0, like
        ``orebro``): such a log cannot feed a temporal map. Raised lazily.
    """
    p = _as_path(path)
    return _carmen_scans(p, _read_text_lines(p))


# -- sonar CSV ---------------------------------------------------------------------


def _sonar_scans(path: Path, lines: Iterator[str], rate: float) -> Iterator[Scan]:
    header = ""
    lineno = 0
    for lineno, line in enumerate(lines, start=1):  # noqa: B007 - lineno is used below
        header = line.strip()
        if header and not header.startswith("#"):
            break
    columns = [c.strip() for c in header.split(",")]
    sensors = sum(1 for c in columns if re.fullmatch(r"S\d+", c))
    if sensors == 0 or columns[:sensors] != [f"S{k}" for k in range(1, sensors + 1)]:
        raise LogFormatError(f"{path}: a sonar CSV starts with the header S1,…,Sn[,LABEL]")
    step = 2 * math.pi / sensors
    bad = _BadLines(path)
    index = 0
    row = -1
    first_row = lineno + 1
    for lineno, line in enumerate(lines, start=first_row):
        text = line.strip()
        if not text:
            continue
        row += 1  # the row's position sets its time, even when the row is skipped
        fields = text.split(",")
        if len(fields) != len(columns):
            bad.skip(lineno, f"{len(fields)} fields, the header has {len(columns)}")
            continue
        try:
            ranges = _floats(fields[:sensors])
            _check_ranges(ranges)
        except ValueError as exc:
            bad.skip(lineno, str(exc))
            continue
        yield Scan(row / rate, ranges, None, None, index, 0.0, (sensors - 1) * step)
        index += 1
    bad.summary()
    if index == 0:
        raise LogFormatError(f"{path}: no readings after the header")


def read_sonar_csv(path: str | os.PathLike[str], rate: float = SONAR_RATE) -> Iterator[Scan]:
    """Readings of a sonar CSV (header ``S1,…,Sn[,LABEL]``), ``t = row / rate``.

    Yields
    ------
    Scan
        ``ranges`` of shape ``(n,)`` (S1 first), ``pose=None``, ``max_range=None``.

    Raises
    ------
    LogReadError, LogFormatError
        As :func:`read_scans`.
    """
    if not rate > 0.0:
        raise ValueError(f"rate must be positive, got {rate}")
    p = _as_path(path)
    return _sonar_scans(p, _read_text_lines(p), rate)


# -- entry points ------------------------------------------------------------------


def read_scans(path: str | os.PathLike[str]) -> Iterator[Scan]:
    """Scans of any log this module reads, in time order (format detected).

    Parameters
    ----------
    path
        A CARMEN log, g2o file or sonar CSV, plain or compressed; or a ROS bag
        (a :class:`dtem.tools.bags.BagLog` to choose its topics).

    Yields
    ------
    Scan
        See :class:`Scan`; ``t`` never decreases.

    Raises
    ------
    LogReadError
        The file is missing or unreadable (raised at once).
    LogFormatError
        The file is not a log (raised at once), or it holds no usable scan
        (raised while iterating).
    """
    kind = detect_format(path)
    if kind == "sonar-csv":
        return read_sonar_csv(path)
    if kind in ("rosbag2", "rosbag1"):
        from .bags import read_bag

        return read_bag(path)
    return read_carmen(path)


def load_scans(path: str | os.PathLike[str]) -> list[Scan]:
    """All scans of ``path`` as a list (see :func:`read_scans`)."""
    return list(read_scans(path))


def count_scans(path: str | os.PathLike[str]) -> int:
    """How many scans :func:`read_scans` yields at most, without parsing numbers.

    Cheap (one pass over the lines), meant for progress bars: bad lines that
    the reader would skip are still counted.
    """
    kind = detect_format(path)
    if kind in ("rosbag2", "rosbag1"):
        from .bags import count_bag_scans

        return count_bag_scans(path)
    p = _as_path(path)
    if kind == "sonar-csv":
        rows = sum(1 for line in _read_text_lines(p) if line.strip() and line[0] != "#")
        return max(rows - 1, 0)
    return sum(1 for line in _read_text_lines(p) if line.startswith(("FLASER ", "ROBOTLASER1 ")))


def split_halves(scan: Scan) -> tuple[Scan, Scan]:
    """Split a scan into its left and right halves (modalities ``laser_left`` / ``laser_right``).

    The right half is the first ``n // 2`` beams, the left half the last
    ``n // 2``; for an odd ``n`` the middle beam (straight ahead) is in
    neither, so both halves always have the same length. Time, pose, index
    and maximum range are kept; the bearings are those of each half.

    Returns
    -------
    (left, right)
        Two scans with ``ranges`` of shape ``(n // 2,)``.
    """
    n = scan.ranges.shape[0]
    half = n // 2
    if half == 0:
        raise ValueError("a scan of one beam has no halves")
    right = scan.ranges[:half].copy()
    left = scan.ranges[n - half :].copy()
    r_span: tuple[float | None, float | None] = (None, None)
    l_span: tuple[float | None, float | None] = (None, None)
    if scan.angle_min is not None and scan.angle_max is not None and n > 1:
        step = (scan.angle_max - scan.angle_min) / (n - 1)
        r_span = (scan.angle_min, scan.angle_min + (half - 1) * step)
        l_span = (scan.angle_max - (half - 1) * step, scan.angle_max)
    return (
        replace(scan, ranges=left, angle_min=l_span[0], angle_max=l_span[1]),
        replace(scan, ranges=right, angle_min=r_span[0], angle_max=r_span[1]),
    )
