"""Freed big buffers go back to the system (dtem.mesh.memory), as a node's
snapshots need: measured in a fresh process, whose malloc nobody tuned yet."""

from __future__ import annotations

import subprocess
import sys

import pytest

CHURN = """
import sys, threading
from dtem.mesh.memory import return_big_buffers

def rss_mb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20

if sys.argv[1] == "on":
    assert return_big_buffers()

def churn():  # as a learner thread makes snapshots: 16 MB blocks, freed each time
    for _ in range(6):
        block = bytearray(16 << 20)  # zeroed: every page touched
        del block

churn_thread = threading.Thread(target=churn)
before = rss_mb()
churn_thread.start()
churn_thread.join()
print(rss_mb() - before)
"""


def _kept_mb(mode: str) -> float:
    out = subprocess.run(
        [sys.executable, "-c", CHURN, mode], capture_output=True, text=True, timeout=60, check=True
    )
    return float(out.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc and /proc")
def test_big_buffers_freed_in_a_thread_go_back_to_the_system() -> None:
    assert _kept_mb("on") < 4.0
    # the control: glibc's own adjustment keeps a block's pages (mallopt(3))
    assert _kept_mb("off") >= 8.0
