"""``dtem locate``: where each modality thinks the robot is, with landmark names.

Asks every node of the mesh for its status (``dtem/M/*/status``) and prints,
per modality, the hypotheses of its last activity list (best first) with the
strongest landmark label associated with each through cross edges (ALGORITHM
§6, "attaching landmark information"), and its continuity. A landmark node
shows the labels of its own receptors.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from dtem.tools.meshtool import ToolError

__all__ = ["locate", "register"]


def locate(transport: Any, mesh: str, *, timeout: float = 5.0) -> list[Any]:
    """The :class:`dtem.wire.Status` of every node answering on ``mesh``, by modality."""
    from dtem.tools.meshtool import live_nodes

    from dtem import wire as w
    from dtem.core.errors import InputError
    from dtem.mesh import keys

    out: dict[str, Any] = {}
    for mod in sorted(live_nodes(transport, mesh, timeout)):
        key = keys.status(mesh, mod)
        if not transport.wait_queryable(key, timeout):
            continue
        for r in transport.get(key, timeout=timeout):
            if not r.ok:
                continue
            try:
                st = w.decode(r.payload, (w.Status,), max_size=None)
            except InputError:
                continue
            out[st.modality] = st
    return [out[m] for m in sorted(out)]


def _row(st: Any) -> dict[str, Any]:
    return {
        "modality": st.modality,
        "t": st.t,
        "continuity": st.continuity,
        "events": st.events,
        "receptors": st.stats.get("receptors"),
        "hypotheses": [
            {
                "id": h.id,
                "activity": h.activity,
                "confidence": h.confidence,
                "verified": h.verified,
                "offset": None if h.offset is None else list(h.offset),
                "sensors": h.sensors,
                "pose": None if h.pose is None else list(h.pose),
                "label": h.label,
                "landmark": h.landmark,
                "landmark_weight": h.landmark_weight,
            }
            for h in st.top
        ],
    }


def _fmt(v: float | None, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def register(subparsers: Any) -> None:
    from dtem.tools.meshtool import add_mesh_args

    p: argparse.ArgumentParser = subparsers.add_parser(
        "locate",
        help="print each modality's top hypotheses with their landmark labels",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    add_mesh_args(p, timeout=3.0)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dtem.tools.meshtool import open_transport

    tp = open_transport(args)
    try:
        found = locate(tp, args.mesh, timeout=args.timeout)
    finally:
        tp.close()
    if not found:
        raise ToolError(f"no node answers on mesh {args.mesh!r} within {args.timeout:g} s")
    rows = [_row(st) for st in found]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for r in rows:
        print(
            f"{r['modality']}: t={_fmt(r['t'])} continuity={_fmt(r['continuity'])} "
            f"events={r['events']} receptors={r['receptors']}"
        )
        if not r["hypotheses"]:
            print("  (no hypothesis)")
        for h in r["hypotheses"]:
            name = h["label"] or h["landmark"]
            where = "" if h["pose"] is None else " at ({:.1f}, {:.1f})".format(*h["pose"][:2])
            lm = "" if name is None else f"  landmark {name!r}"
            if h["landmark_weight"] is not None:
                lm += f" (ω {h['landmark_weight']:.2f})"
            sure = "" if h["confidence"] is None else f"confidence {h['confidence']:.2f}, "
            if h["offset"] is not None:  # verified: where the robot is from that place
                where += " offset ({:+.2f} m, {:+.2f} m, {:+.2f} rad)".format(*h["offset"])
            print(f"  r{h['id']}: {sure}activity {h['activity']:.3f}{where}{lm}")
    return 0
