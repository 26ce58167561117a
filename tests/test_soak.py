"""The soak, short (issue 15): ``tools/dev/soak.py`` for one minute, store, two
nodes and the feeder as real processes over loopback Zenoh, looping
freiburg-079. At a rate the nodes keep up with on a shared CI machine, not a
sample may be lost and no process's memory may keep growing after the
warm-up. The ten-minute run at 10 000 samples/s is in docs/reliability.md."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.mesh, pytest.mark.soak, pytest.mark.slow, pytest.mark.timeout(600)]

#: samples/s to each node: a node here takes some 5 000 (docs/reliability.md)
RATE = 2000
#: MB/min after the first 30 s. A node that falls behind grows by hundreds of MB
#: a minute (its queue), a leak of 170 bytes a sample by 20 here. Not the 1 MB/min
#: target, which is for a map that has stopped growing: in its first minute a
#: looped log still adds places, and every snapshot put steps up the RSS of the
#: node and the store (the allocator keeps the buffers); with one every 10 s the
#: steps flatten out by 30 s. Measured: 0.8 - 8.3 MB/min.
MAX_SLOPE = 20.0


def test_soak_for_a_minute_loses_nothing_and_memory_stays_flat(freiburg, tmp_path) -> None:
    run = subprocess.run(
        [sys.executable, "-m", "dtem.tools.dev.soak", "--log", str(freiburg), "--minutes", "1",
         "--rate", str(RATE), "--batch", "20", "--warmup", "30", "--every", "5",
         "--snapshot-every", "10", "--keep", str(tmp_path)],
        capture_output=True, text=True, timeout=540,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout)
    figures = json.dumps(
        {
            "feeder": out["feeder"],
            "nodes": {m: {k: v for k, v in n.items() if k != "map_growth"}
                      for m, n in out["nodes"].items()},
            "slopes": {p: v["rss_slope_mb_per_min"] for p, v in out["processes"].items()},
            "load": out["load_average"],
        }
    )  # fmt: skip
    assert out["feeder"]["drained"], figures
    assert out["feeder"]["rate_achieved"] > 0.95 * RATE, figures
    for m, node in out["nodes"].items():
        assert node["sent"] == 60 * RATE, figures
        assert node["lost"] == 0 and node["rejected"] == {}, figures
        assert node["unaccounted"] == 0, figures
        assert node["snapshots"] >= 1, figures
        assert out["latency_per_minute"][m], figures  # its lists came back, matched
    assert out["store"]["puts"] >= 2 and out["store"]["failed"] == {}, figures
    for name, proc in out["processes"].items():
        assert proc["exit_code"] == 0, (name, figures)
        slope = proc["rss_slope_mb_per_min"]
        assert slope is not None and slope <= MAX_SLOPE, (name, figures)
