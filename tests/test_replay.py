"""``dtem replay`` in process: the events file format, snapshots, and bad input."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from dtem.cli import main
from dtem.core import Learner

DATA = (Path(__file__).resolve().parents[1] / ".." / "shared" / "data").resolve()
SEATTLE = DATA / "carmen" / "seattle-corrected.log.gz"
SONAR = DATA / "sonar" / "wall-following-24.csv"
KEYS = [
    "t",
    "modality",
    "cls",
    "similarity",
    "pose",
    "hypotheses",
    "continuity",
    "receptors",
    "edges",
]
HYP_KEYS = ["id", "seq_id", "activity", "confidence", "verified", "offset", "pose", "sensors"]

pytestmark = pytest.mark.skipif(not SEATTLE.exists(), reason=f"shared data not found at {DATA}")


@pytest.mark.slow
def test_events_file_and_snapshot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, snap = tmp_path / "ev.jsonl", tmp_path / "map.dtem"
    assert main(["replay", str(SEATTLE), "--out", str(out), "--snapshot", str(snap)]) == 0
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(lines) > 100
    assert all(list(e) == KEYS for e in lines)
    assert all(e["modality"] == "laser" and len(e["pose"]) == 3 for e in lines)
    hyps = [h for e in lines for h in e["hypotheses"]]
    assert hyps and all(list(h) == HYP_KEYS for h in hyps)
    assert [e["t"] for e in lines] == sorted(e["t"] for e in lines)
    lrn = Learner.from_bytes(snap.read_bytes())
    assert lrn.stats()["receptors"] == lines[-1]["receptors"]
    assert "laser:" in capsys.readouterr().out
    # the file is what dtem eval reads
    assert main(["eval", str(SEATTLE), "--events", str(out), "--json"]) == 0
    scores = json.loads(capsys.readouterr().out)
    assert "dtem[laser]" in json.dumps(scores)


def test_sonar_csv_replays_as_one_modality(tmp_path: Path) -> None:
    out = tmp_path / "ev.jsonl"
    assert main(["replay", str(SONAR), "--out", str(out), "--limit", "500"]) == 0
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert lines and {e["modality"] for e in lines} == {"sonar"}


def test_bad_input_gives_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(tmp_path / "missing.log")]) == 2
    assert "missing.log" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text('{"sigma_0": 0}')
    assert main(["replay", str(SEATTLE), "--params", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "sigma_0" in err and "\n" not in err


def test_map_continues_a_saved_map_after_its_clock(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    m1, m2 = tmp_path / "m1.dtem", tmp_path / "m2.dtem"
    assert main(["replay", str(SEATTLE), "--limit", "120", "--snapshot", str(m1)]) == 0
    first = Learner.from_bytes(m1.read_bytes())
    clock = first.last_time
    assert clock is not None
    capsys.readouterr()
    args = ["replay", str(SEATTLE), "--limit", "120", "--map", str(m1)]
    assert main([*args, "--snapshot", str(m2)]) == 0
    out = capsys.readouterr().out
    how = r"continuing the map; its clock is at ([0-9.]+) s"
    m = re.search(r"time offset \+([0-9.]+) s \(" + how + r"\)", out)
    assert m, out
    assert float(m.group(2)) == pytest.approx(clock, abs=0.05)
    again = Learner.from_bytes(m2.read_bytes())
    assert again.stats()["samples"] == 240
    # the second run starts more than max_delay after the first one ended
    from dtem.tools.replay import first_time

    t0 = first_time(SEATTLE)
    assert t0 is not None and t0 + float(m.group(1)) > clock + first.params.max_delay
    # ... and recognises the route: most of its events need no new receptor
    m = re.search(r"this run: (\d+) events, (\d+) without a new receptor", out)
    assert m and int(m.group(2)) > 0.8 * int(m.group(1)), out
    # keeping the log's times on a map that is past them is refused, in one line
    assert main([*args, "--time-offset", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert "time would go backwards; use --time-offset auto" in err and "\n" not in err
    params = tmp_path / "p.json"
    params.write_text("{}")
    assert main([*args, "--params", str(params)]) == 2
    assert "--map keeps the map's own parameters" in capsys.readouterr().err


def test_motion_is_speed_and_turn_rate_from_the_poses() -> None:
    """``motion`` samples: forward speed and turn rate between a scan's pose and
    the one before (none for the first scan, one without a pose, or no time)."""
    from types import SimpleNamespace as Scan

    import numpy as np
    from dtem.tools.publish import split_scans

    r = np.ones(4)
    scans = [
        Scan(t=0.0, ranges=r, pose=(1.0, 1.0, math.pi / 2)),
        Scan(t=0.5, ranges=r, pose=(1.0, 1.2, math.pi / 2 + 0.1)),  # 0.2 m ahead, turned
        Scan(t=0.5, ranges=r, pose=(1.0, 1.2, math.pi / 2 + 0.1)),  # no time passed
        Scan(t=1.0, ranges=r, pose=None),
        Scan(t=1.5, ranges=r, pose=(1.0, 1.1, -math.pi + 0.05)),  # from the pose at 0.5
    ]
    steps = list(split_scans(scans, ["laser", "motion"]))
    assert ["motion" in s for _, s, _ in steps] == [False, True, False, False, True]
    assert steps[1][1]["motion"] == pytest.approx([0.4, 0.2], abs=1e-6)
    # backwards along the heading at 0.5; the turn wraps the long way round
    v, w = steps[4][1]["motion"]
    assert v == pytest.approx(-0.1 * math.cos(0.1), abs=1e-6)
    assert w == pytest.approx(math.remainder(-math.pi + 0.05 - (math.pi / 2 + 0.1), math.tau))


def test_replay_fuses_the_laser_with_its_motion(tmp_path: Path, capsys) -> None:
    out = tmp_path / "ev.jsonl"
    assert main(["replay", str(SEATTLE), "--modalities", "laser,motion", "--out", str(out)]) == 0
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert {x["modality"] for x in lines} == {"laser", "motion"}
    printed = capsys.readouterr().out
    assert re.search(r"motion: 240 samples, \d+ events", printed)  # the first scan has none
    assert not re.search(r"laser: .* 0 cross edges", printed)
