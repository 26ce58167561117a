"""Developer script: a screenshot of a dashboard recording, made by Rerun's
headless viewer (bound to 127.0.0.1), at the recording's last time.

    python -m dtem.tools.dev.dashboard_shot dtem-demo.rrd docs/img/dashboard.png

Needs a GPU or a software renderer: on a machine without GPU, Mesa's Vulkan
driver (Debian: ``apt-get install mesa-vulkan-drivers``) with
``WGPU_BACKEND=vulkan``; the GL path fails headless ("Failed to get render
context").
"""

from __future__ import annotations

import argparse
import os
import subprocess
from pathlib import Path


def last_time(rrd: Path) -> float:
    """The largest value of timeline ``t`` (seconds) in the recording."""
    from rerun.chunk import RrdReader

    best = 0.0
    for chunk in RrdReader(rrd).store().stream():
        if "t" in chunk.timeline_names:
            col = chunk.to_record_batch().column("t")
            vals = [v for v in col.cast("int64").to_pylist() if v is not None]
            if vals:
                best = max(best, max(vals) / 1e9)
    return best


def main(argv: list[str] | None = None) -> int:
    from dtem.tools.dashboard import free_port, rerun_binary, wait_port
    from rerun.experimental import ViewerClient

    p = argparse.ArgumentParser(prog="dashboard_shot", description=__doc__)
    p.add_argument("rrd", type=Path)
    p.add_argument("png", type=Path)
    p.add_argument("--size", default="1600x1000", help="window size in points")
    args = p.parse_args(argv)
    port = free_port()
    env = dict(os.environ)
    env.setdefault("WGPU_BACKEND", "vulkan")
    viewer = subprocess.Popen(
        [rerun_binary(), "--headless", "--bind", "127.0.0.1", "--port", str(port),
         "--window-size", args.size, "--hide-welcome-screen"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        wait_port(port, viewer, 60.0)
        client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
        client.open(str(args.rrd.resolve()))
        t = last_time(args.rrd)
        # loading is asynchronous: ask for the state until the recording is there
        for _ in range(100):
            try:
                client.set_time("t", duration=t, play_state="paused")
                break
            except Exception:
                client.get_state()
        client.get_state()
        client.save_screenshot(str(args.png.resolve()))
    finally:
        viewer.terminate()
        viewer.wait(20)
    print(f"{args.png}: screenshot at t = {t:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
