"""How fast ``dtem --help`` answers, beside a bare Python start (JSON on stdout).

    python tools/bench/cli.py [--repeats 7]

Issue 16 asks for well under half a second. Each figure is the median of
``--repeats`` runs of a fresh process; ``python -c pass`` and ``python -c
"import numpy"`` are what any Python command pays before its first line.
(``tests/test_cli.py`` checks what makes the difference: no numba, pydantic,
rosbags or rerun is imported by any ``--help``.)
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path


def median_s(cmd: list[str], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, timeout=60)
        times.append(time.perf_counter() - t0)
    return round(statistics.median(times), 3)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    dtem = Path(sys.executable).with_name("dtem")
    cmd = [str(dtem)] if dtem.exists() else [sys.executable, "-m", "dtem.cli"]
    out = {
        "python -c pass": median_s([sys.executable, "-c", "pass"], args.repeats),
        "python -c 'import numpy'": median_s([sys.executable, "-c", "import numpy"], args.repeats),
    }
    for sub in ([], ["replay"], ["node"], ["eval"]):
        out[" ".join(["dtem", *sub, "--help"])] = median_s([*cmd, *sub, "--help"], args.repeats)
    print(json.dumps({"median_s": out, "target_s": 0.5}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
