"""``dtem params``: print the learner's effective parameters as JSON.

Without arguments it prints the defaults (ALGORITHM §3.2, and the measured
per-modality settings of ``docs/results.md``); with ``--params FILE`` the
parameters that file gives. The output is itself a valid ``--params`` file:
edit a copy and pass it to ``dtem replay``, ``dtem node`` or ``dtem demo``.
A file needs to name only what it changes, e.g.
``{"modalities": {"laser": {"recognition": {"confirm": 15}}}}``: everything
it leaves out, in a modality it names too, keeps its default.
``--modality NAME`` prints only the preprocessing and clustering that
modality gets.
"""

from __future__ import annotations

import argparse
import json
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser(
        "params",
        help="print the learner's effective parameters (a --params file template)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--params", metavar="FILE", help="parameters to load instead of the defaults")
    p.add_argument("--modality", metavar="NAME", help="only what modality NAME gets")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dtem.core import Params

    params = Params.from_file(args.params) if args.params else Params()
    data = (
        params.modality(args.modality).model_dump(mode="json")
        if args.modality
        else params.model_dump(mode="json")
    )
    print(json.dumps(data, indent=2))
    return 0
