"""``dtem replay`` in process: the events file format, snapshots, and bad input."""

from __future__ import annotations

import json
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
