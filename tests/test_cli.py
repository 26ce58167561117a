"""The first hour of a new user: a --help that loads no heavy module, start
and exit lines of the node and the store, a landmark on the log's clock
during a replay."""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dtem import wire as w
from dtem.cli import COMMANDS, main
from dtem.mesh import keys

HEAVY = ("numba", "rerun", "rosbags", "pydantic", "dtem.core.learner", "dtem.mesh.node")
COMMAND_NAMES = [
    "replay", "params", "node", "store", "schemas", "eval", "landmark", "locate", "map",
    "dashboard", "demo", "sim", "experiment", "ros2",
]  # fmt: skip


def test_every_command_is_checked() -> None:
    assert len(COMMAND_NAMES) == len(COMMANDS)


@pytest.mark.parametrize("command", ["", *COMMAND_NAMES])
def test_help_loads_no_heavy_module(command: str) -> None:
    code = (
        "import sys, dtem.cli\n"
        f"argv = {[c for c in (command, '--help') if c]!r}\n"
        "try:\n    dtem.cli.main(argv)\nexcept SystemExit:\n    pass\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules), file=sys.stderr)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "usage: dtem" in r.stdout
    assert r.stderr.strip().splitlines()[-1] == "[]"


def _wait_for_line(mesh, p, text: str, timeout: float = 30.0) -> str:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        log = mesh.log_of(p)
        if text in log:
            return str(log)
        if p.poll() is not None:
            break
        # the log is a file the subprocess writes: wait on the process between looks
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(timeout=0.05)
    raise AssertionError(f"{text!r} not in {mesh.log_of(p)}")


@pytest.mark.slow
@pytest.mark.mesh
@pytest.mark.timeout(180)
def test_node_and_store_print_one_line_at_start_and_at_exit(mesh, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    db = tmp_path / "maps.db"
    store = mesh.store(db)
    log = _wait_for_line(mesh, store, "dtem store: mesh")
    assert f"dtem store: mesh {mesh.name}, connect {mesh.endpoint}" in log
    assert f"{db}: new database" in log
    node = mesh.node("laser")
    log = _wait_for_line(mesh, node, "dtem node: mesh")
    assert f"dtem node: mesh {mesh.name}, modality laser, connect {mesh.endpoint}" in log
    assert log.rstrip().endswith("new map") or "; new map" in log
    assert mesh.stop(node) == 0
    log = _wait_for_line(mesh, node, "dtem node: stopped")
    assert "final snapshot written (0 receptors, 0 edges, 0 samples), stored as version 1" in log
    again = mesh.node("laser")
    log = _wait_for_line(mesh, again, "dtem node: mesh")
    assert "restored map: 0 receptors, 0 edges, 0 samples" in log
    assert mesh.stop(again) == 0
    assert "stored as version 2" in _wait_for_line(mesh, again, "dtem node: stopped")
    assert mesh.stop(store) == 0
    log = _wait_for_line(mesh, store, "dtem store: stopped")
    assert f"2 snapshot(s) stored this run, {db}: 1 map(s): dtem/{mesh.name}/maps/laser v2" in log


@pytest.mark.slow
@pytest.mark.mesh
@pytest.mark.timeout(180)
def test_a_landmark_takes_the_log_clock_during_a_replay(  # type: ignore[no-untyped-def]
    mesh, freiburg_scans, params_file, capsys
) -> None:
    from dtem.tools.publish import split_scans

    from dtem.mesh.feeder import Feeder

    mesh.node("landmarks", "--snapshot-every", "0")
    mesh.node("laser_left", "--params", str(params_file), "--snapshot-every", "0")
    steps = list(split_scans(freiburg_scans[:30], ["laser_left"]))
    feeder = Feeder(mesh.transport, mesh.name, ["laser_left"], sync=False, rate=None)
    feeder.wait_ready(timeout=60)
    feeder.feed(steps)
    feeder.close()
    log_t = freiburg_scans[29].t  # 7.5 s into the log, far from the wall clock
    zflags = ["--mesh", mesh.name, "--connect", mesh.endpoint]
    assert main(["landmark", *zflags, "door"]) == 0
    assert f"landmark 'door' at t={log_t:.3f}: learned" in capsys.readouterr().out
    (reply,) = mesh.transport.get(keys.status(mesh.name, "landmarks"))
    st = w.decode(reply.payload, (w.Status,), max_size=None)
    assert st.last_sample_t == log_t and st.labels == {"door": 0} and not st.rejected
    # --time still wins
    assert main(["landmark", *zflags, "desk", "--time", "100"]) == 0
    assert "landmark 'desk' at t=100.000" in capsys.readouterr().out
