"""Map export: JSON and GraphML of receptors, edges and cross edges, read
from a :class:`~.state.LearnerState` (``Learner.state()``, or a decoded
snapshot: no learner needs to be built).

Node keys: ``r<id>`` for a local receptor, ``m:<modality>:<remote id>`` for a
cross-mirror receptor. Creation poses are included where known.
"""

from __future__ import annotations

from typing import Any
from xml.sax.saxutils import escape, quoteattr

from . import graph as g
from .state import LearnerState

__all__ = ["graphml_of", "map_graphml", "map_json"]


def map_json(state: LearnerState) -> dict[str, Any]:
    """Receptors, mirrors, edges and cross edges of a learner's state
    (:meth:`~.learner.Learner.state`) as plain JSON-ready values."""
    mods = state.remote_modalities
    rmod, rid = state.ri(g.RI_MOD).tolist(), state.ri(g.RI_ID).tolist()
    cls, seq = state.ri(g.RI_CLS).tolist(), state.ri(g.RI_SEQ).tolist()
    alpha, t = state.rf(g.RF_ALPHA).tolist(), state.rf(g.RF_T).tolist()
    poses = state.poses()
    receptors: list[dict[str, Any]] = []
    mirrors: list[dict[str, Any]] = []
    edges: list[dict[str, Any]] = []
    cross: list[dict[str, Any]] = []
    keys: list[str] = []
    for i in range(state.n_receptors):
        mod = rmod[i]
        if mod < 0:
            pose = poses[i]
            receptors.append(
                {
                    "id": rid[i],
                    "cls": cls[i],
                    "seq_id": seq[i],
                    "activity": alpha[i],
                    "t": t[i],
                    "pose": None if pose is None else list(pose),
                }
            )
            keys.append(f"r{rid[i]}")
        else:
            mirrors.append({"modality": mods[mod], "id": rid[i], "activity": alpha[i], "t": t[i]})
            keys.append(f"m:{mods[mod]}:{rid[i]}")
    ef, ei = state.arrays["ef"], state.arrays["ei"]
    src_row, dst_row = g.EI_SRC - g.EI_FIRST, g.EI_DST - g.EI_FIRST
    for e in range(ef.shape[1]):
        src, dst = int(ei[src_row, e]), int(ei[dst_row, e])
        if src < 0:
            continue  # a freed slot
        item = {
            "src": keys[src],
            "dst": keys[dst],
            "delta": float(ef[g.EF_DELTA, e]),
            "sigma": float(ef[g.EF_SIGMA, e]),
            "omega": float(ef[g.EF_OMEGA, e]),
            "lambda": float(ef[g.EF_LAM, e]),
            "tau": float(ef[g.EF_TAU, e]),
        }
        (cross if rmod[src] >= 0 else edges).append(item)
    return {
        "modality": state.modality,
        "stats": dict(state.counts),
        "receptors": receptors,
        "mirrors": mirrors,
        "edges": edges,
        "cross_edges": cross,
    }


_NODE_KEYS = (
    ("kind", "string"),
    ("cls", "long"),
    ("seq_id", "long"),
    ("activity", "double"),
    ("x", "double"),
    ("y", "double"),
    ("theta", "double"),
    ("modality", "string"),
)
_EDGE_KEYS = (
    ("delta", "double"),
    ("sigma", "double"),
    ("omega", "double"),
    ("lambda", "double"),
    ("tau", "double"),
    ("cross", "boolean"),
)


def map_graphml(state: LearnerState) -> str:
    """A learner's map as a GraphML document (directed multigraph)."""
    return graphml_of(map_json(state))


def graphml_of(m: dict[str, Any]) -> str:
    """GraphML of a map in the format of :func:`map_json` (either learner's)."""
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<graphml xmlns="http://graphml.graphdrawing.org/xmlns">',
    ]
    for name, typ in _NODE_KEYS:
        out.append(f'<key id="{name}" for="node" attr.name="{name}" attr.type="{typ}"/>')
    for name, typ in _EDGE_KEYS:
        out.append(f'<key id="{name}" for="edge" attr.name="{name}" attr.type="{typ}"/>')
    out.append(f'<graph id={quoteattr(m["modality"])} edgedefault="directed">')

    def data(key: str, value: object) -> str:
        if isinstance(value, bool):
            value = "true" if value else "false"
        return f'<data key="{key}">{escape(str(value))}</data>'

    for r in m["receptors"]:
        d = [
            data("kind", "receptor"),
            data("cls", r["cls"]),
            data("seq_id", r["seq_id"]),
            data("activity", r["activity"]),
        ]
        if r["pose"] is not None:
            d += [data("x", r["pose"][0]), data("y", r["pose"][1]), data("theta", r["pose"][2])]
        out.append(f"<node id={quoteattr('r' + str(r['id']))}>{''.join(d)}</node>")
    for mi in m["mirrors"]:
        key = f"m:{mi['modality']}:{mi['id']}"
        d = [
            data("kind", "mirror"),
            data("modality", mi["modality"]),
            data("activity", mi["activity"]),
        ]
        out.append(f"<node id={quoteattr(key)}>{''.join(d)}</node>")
    for cross, items in ((False, m["edges"]), (True, m["cross_edges"])):
        for e in items:
            d = [data(k, e[k]) for k in ("delta", "sigma", "omega", "lambda", "tau")]
            d.append(data("cross", cross))
            out.append(
                f"<edge source={quoteattr(e['src'])} target={quoteattr(e['dst'])}>"
                f"{''.join(d)}</edge>"
            )
    out += ["</graph>", "</graphml>"]
    return "\n".join(out) + "\n"
