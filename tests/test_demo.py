"""`dtem demo` on a shortened real log, as a user runs it (a subprocess): the
JSON table, the recording, and no process left behind, also after Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

pytestmark = [pytest.mark.mesh, pytest.mark.slow, pytest.mark.timeout(300)]

SHIPPED = Path(__file__).resolve().parents[1] / "tools" / "data" / "aces-corrected.log.gz"


def _left_behind(mesh: str) -> list[str]:
    """Command lines of running processes that name ``mesh``."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if mesh in cmd:
            out.append(cmd)
    return out


def _demo(*args: str, **kw) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "dtem.cli", "demo", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
        **kw,
    )


def test_shipped_log_is_package_data():
    from dtem.tools.demo import default_log, shipped_log

    assert shipped_log() == SHIPPED and SHIPPED.is_file()
    assert 100_000 < SHIPPED.stat().st_size < 1_000_000
    assert default_log().is_file()


def test_demo_on_a_shortened_log(tmp_path):
    mesh = f"demo-{uuid.uuid4().hex[:8]}"
    save = tmp_path / "demo.rrd"
    args = ["--log", str(SHIPPED), "--limit", "200", "--json", "--save", str(save)]
    p = _demo(*args, "--mesh", mesh, cwd=tmp_path)
    out, err = p.communicate(timeout=240)
    assert p.returncode == 0, err.decode(errors="replace")[-3000:]
    res = json.loads(out)
    assert res["scans"] == 200
    mods = res["modalities"]
    assert set(mods) == {"laser", "motion", "landmarks"}
    for m in ("laser", "motion"):
        assert mods[m]["events"] > 50 and mods[m]["receptors"] > 10 and mods[m]["edges"] > 0
        assert mods[m]["cross_edges"] > 0
    names = [r["name"] for r in res["results"]]
    assert names == [
        "dtem[laser]",
        "dtem[motion]",
        "nearest-neighbour",
        "sequence-10",
        "nn-top5+verify",
    ]
    for r in res["results"]:
        assert {"auc_pr", "r_at_99p", "answered", "revisits"} <= set(r)
    lm = res["landmarks"]
    assert lm["places"] == 4 and lm["given"] >= 4 and set(lm["labels"]) <= {
        "place A", "place B", "place C", "place D"
    }  # fmt: skip
    assert mods["landmarks"]["events"] == lm["given"]
    assert not res["rejected"] and res["wall_s"] > 0
    assert save.is_file() and res["recording"] == str(save)
    from rerun.chunk import RrdReader

    ents = {c.entity_path for c in RrdReader(save).store().stream()}
    assert {"/laser/graph", "/motion/continuity", "/log"} <= ents
    assert b"scan" in err  # the progress bar
    assert not _left_behind(mesh)


def test_demo_table_and_ctrl_c_leave_nothing_behind(tmp_path):
    mesh = f"demo-{uuid.uuid4().hex[:8]}"
    p = _demo("--log", str(SHIPPED), "--no-save", "--mesh", mesh, cwd=tmp_path)
    # wait until the feeding has started (the bar), then interrupt as a terminal would
    seen = b""
    while b"scan" not in seen:
        chunk = p.stderr.read1(4096)  # type: ignore[union-attr]
        assert chunk, f"the demo ended early: {seen.decode(errors='replace')[-2000:]}"
        seen += chunk
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, (seen + err).decode(errors="replace")[-3000:]
    assert not _left_behind(mesh)


def test_readme_starts_with_the_demo_and_its_table_names_real_commands():
    import re

    from dtem.cli import COMMANDS, build_parser

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    block = text.split("```bash\n", 1)[1].split("```", 1)[0].splitlines()
    assert block == [
        "pip install -e . && dtem demo",
        "pip install -e '.[test]' && python -m pytest",
    ]
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    named = set(re.findall(r"^\| `dtem (\w+)", text, flags=re.M))
    assert named == set(sub.choices), (named ^ set(sub.choices), COMMANDS)
