"""Replaying a log again into a running node, as a user does: ``dtem replay
--publish`` as a subprocess against a store and a node that keep running
(subprocesses too). The replay continues the node's clock, so every pass is
learned and the route is recognised; a pass whose times go backwards is
rejected, said so, and the exit code tells."""

from __future__ import annotations

import os
import queue
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dtem import wire as w
from dtem.mesh import keys

pytestmark = [pytest.mark.mesh, pytest.mark.slow, pytest.mark.timeout(300)]

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
ACES = (DATA / "carmen" / "aces-corrected.log.gz").resolve()
LIMIT = 150  # 424 s of the ACES log, about a second a pass
OFFSET = re.compile(r"^time offset ([+-][0-9.]+) s", re.M)
FIGURES = re.compile(
    r"(\d+) events, (\d+) \(\d+%\) without a new receptor, mean continuity ([0-9.]+)"
)


@pytest.fixture
def aces() -> Path:
    if not ACES.is_file():
        pytest.skip(f"{ACES} is absent (../shared/data is not mounted)")
    return ACES


def replay(mesh, log: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "dtem.cli", "replay", str(log), "--publish", "--mesh", mesh.name,
         "--rate", "max", "--limit", str(LIMIT), "--connect", mesh.endpoint, *extra],
        capture_output=True,
        text=True,
        timeout=180,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )  # fmt: skip


def status(mesh, mod: str) -> w.Status:
    replies = [r for r in mesh.transport.get(keys.status(mesh.name, mod), timeout=10) if r.ok]
    assert replies, f"no status of {mod}"
    return w.decode(replies[0].payload, (w.Status,), max_size=None)


def first_time(log: Path) -> float:
    from dtem.tools.replay import first_time

    t = first_time(log)
    assert t is not None
    return t


def test_three_passes_into_one_node_are_learned_and_recognised(mesh, aces, tmp_path):
    mesh.store(tmp_path / "maps.db")
    node = mesh.node("laser", "--snapshot-every", "0")
    events: queue.SimpleQueue[w.Event] = queue.SimpleQueue()
    sub = mesh.transport.subscribe(
        keys.events(mesh.name, "laser"), lambda s: events.put(w.decode(s.payload, (w.Event,)))
    )
    t0 = first_time(aces)
    offsets: list[float] = []
    clocks: list[float | None] = []
    printed: list[tuple[int, int, float]] = []
    try:
        for k in range(3):
            r = replay(mesh, aces)
            assert r.returncode == 0, r.stderr[-3000:] + mesh.log_of(node)
            assert "feeding the modalities live on the mesh: laser" in r.stdout, r.stdout
            assert f"{LIMIT} accepted, 0 rejected" in r.stdout, r.stdout
            assert re.search(rf"{LIMIT} scans published in [0-9.]+ s \([0-9]+ a second\)", r.stdout)
            m = OFFSET.search(r.stdout)
            assert m, r.stdout
            offsets.append(float(m.group(1)))
            m = FIGURES.search(r.stdout)
            assert m, r.stdout
            printed.append((int(m.group(1)), int(m.group(2)), float(m.group(3))))
            st = status(mesh, "laser")
            assert st.samples == LIMIT * (k + 1) and not st.rejected, st
            assert st.max_delay == 60.0
            if k:  # more than max_delay after the clock the pass before left
                assert t0 + offsets[k] > clocks[-1] + st.max_delay, (offsets, clocks)
            clocks.append(st.last_sample_t)
        assert offsets[0] == 0.0 and 0 < offsets[1] < offsets[2], offsets

        # every event of the three passes, from the node's event stream
        got: list[w.Event] = []
        end = time.monotonic() + 30
        while len(got) < st.events and time.monotonic() < end:
            try:
                got.append(events.get(timeout=max(0.0, end - time.monotonic())))
            except queue.Empty:
                break
        assert len(got) == st.events, (len(got), st.events)
    finally:
        sub.close()
    bounds = [t0 + o for o in offsets] + [float("inf")]
    passes = [[e for e in got if bounds[k] <= e.t < bounds[k + 1]] for k in range(3)]
    assert sum(map(len, passes)) == len(got)
    cont = [sum(e.continuity or 0.0 for e in p) / len(p) for p in passes]
    known = [sum(e.created is None for e in p) / len(p) for p in passes]
    print(f"mean continuity per pass {cont}, share without a new receptor {known}")
    # what the replay printed is what the node's event stream says
    for k, p in enumerate(passes):
        assert printed[k][:2] == (len(p), sum(e.created is None for e in p)), (k, printed)
        assert printed[k][2] == pytest.approx(cont[k], abs=0.005), (k, printed, cont)
    # the first pass meets every place once; the next ones run along the route
    assert cont[0] < cont[1] <= cont[2] and cont[2] > 0.8, cont
    assert known[0] < known[1] <= known[2] and known[2] > 0.9, known
    # lock-step: the node's map is the in-process learner's on the shifted passes
    from dtem.tools.publish import log_steps, shifted

    from dtem.core import Learner
    from dtem.core.fusion import run_fused

    lrn = Learner(modality="laser")
    for o in offsets:
        run_fused({"laser": lrn}, shifted(log_steps(aces, ["laser"], limit=LIMIT), o))
    replies = [r for r in mesh.transport.get(keys.live_map(mesh.name, "laser"), timeout=10) if r.ok]
    assert replies
    snap = w.decode(replies[0].payload, (w.Snapshot,), max_size=None)
    assert snap.learner == lrn.to_bytes()
    # and no edge spans a pause
    assert max(e["delta"] for e in lrn.to_json()["edges"]) < st.max_delay


def test_a_pass_back_in_time_is_rejected_and_said(mesh, aces, tmp_path):
    mesh.store(tmp_path / "maps.db")
    mesh.node("laser", "--snapshot-every", "0")
    mesh.node("landmarks", "--snapshot-every", "0")
    r = replay(mesh, aces)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "live on the mesh: laser (not landmarks" in r.stdout, r.stdout
    clock = status(mesh, "laser").last_sample_t
    assert clock is not None
    # the pass's last scan has the node's clock's time: not backwards, taken
    back = LIMIT - 1
    line = (
        f"laser rejected {back} samples: time went backwards, the node's clock is at "
        f"{clock:.1f} s; use --time-offset auto"
    )
    for mode in ([], ["--no-sync"]):  # lock-step and windowed tell the same
        r = replay(mesh, aces, "--time-offset", "0", "--modalities", "laser", *mode)
        assert r.returncode == 1, (mode, r.stdout, r.stderr[-3000:])
        assert "time offset +0.0 s (--time-offset)" in r.stdout
        assert f"1 accepted, {back} rejected (time_backwards {back})" in r.stdout, r.stdout
        assert line in r.stderr, r.stderr[-3000:]
    st = status(mesh, "laser")
    assert st.samples == LIMIT + 2 and st.rejected == {"time_backwards": 2 * back}
    assert st.last_sample_t == clock  # a rejected input never moves the clock
    r = replay(mesh, aces, "--no-sync")
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"{LIMIT} accepted, 0 rejected" in r.stdout
    assert status(mesh, "laser").samples == 2 * LIMIT + 2


def test_offset_keeps_a_log_that_goes_on_and_shifts_one_that_goes_back():
    from dtem.tools.publish import continue_offset

    assert continue_offset(5.0, None, 60.0) == 0.0  # a new map: the log's own times
    assert continue_offset(100.2, 100.0, 60.0) == 0.0  # the next part (--start) goes on
    assert continue_offset(0.5, 100.0, 60.0) == 161.0  # again: 160.5 s > 100 s + 60 s
    assert continue_offset(100.0, 100.0, 60.0) == 61.0
