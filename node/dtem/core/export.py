"""Map export: JSON and GraphML of receptors, edges and cross edges.

Node keys: ``r<id>`` for a local receptor, ``m:<modality>:<remote id>`` for a
cross-mirror receptor. Creation poses are included where known.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any
from xml.sax.saxutils import escape, quoteattr

from . import graph as g

if TYPE_CHECKING:
    from .learner import Learner

__all__ = ["graphml_of", "map_graphml", "map_json"]


def _node_key(lrn: Learner, i: int, mods: list[str]) -> str:
    ri = lrn._g.ri
    mod = int(ri[g.RI_MOD, i])
    if mod < 0:
        return f"r{int(ri[g.RI_ID, i])}"
    return f"m:{mods[mod]}:{int(ri[g.RI_ID, i])}"


def map_json(lrn: Learner) -> dict[str, Any]:
    """Receptors, mirrors, edges and cross edges as plain JSON-ready values."""
    st = lrn._g
    n = st.n_receptors
    ri, rf, ei, ef = st.ri, st.rf, st.ei, st.ef
    mods = lrn.remote_modalities
    receptors: list[dict[str, Any]] = []
    mirrors: list[dict[str, Any]] = []
    edges: list[dict[str, Any]] = []
    cross: list[dict[str, Any]] = []
    for i in range(n):
        mod = int(ri[g.RI_MOD, i])
        if mod < 0:
            pose = lrn._rec_pose[i] if i < len(lrn._rec_pose) else None
            receptors.append(
                {
                    "id": int(ri[g.RI_ID, i]),
                    "cls": int(ri[g.RI_CLS, i]),
                    "seq_id": int(ri[g.RI_SEQ, i]),
                    "activity": float(rf[g.RF_ALPHA, i]),
                    "t": float(rf[g.RF_T, i]),
                    "pose": None if pose is None else list(pose),
                }
            )
        else:
            mirrors.append(
                {
                    "modality": mods[mod],
                    "id": int(ri[g.RI_ID, i]),
                    "activity": float(rf[g.RF_ALPHA, i]),
                    "t": float(rf[g.RF_T, i]),
                }
            )
    for e in range(int(st.gs[g.G_HWM])):
        src, dst = int(ei[g.EI_SRC, e]), int(ei[g.EI_DST, e])
        if src < 0:
            continue  # a freed slot
        item = {
            "src": _node_key(lrn, src, mods),
            "dst": _node_key(lrn, dst, mods),
            "delta": float(ef[g.EF_DELTA, e]),
            "sigma": float(ef[g.EF_SIGMA, e]),
            "omega": float(ef[g.EF_OMEGA, e]),
            "lambda": float(ef[g.EF_LAM, e]),
            "tau": float(ef[g.EF_TAU, e]),
        }
        (cross if ri[g.RI_MOD, src] >= 0 else edges).append(item)
    return {
        "modality": lrn.modality,
        "stats": lrn.stats(),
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


def map_graphml(lrn: Learner) -> str:
    """The map as a GraphML document (directed multigraph)."""
    return graphml_of(map_json(lrn))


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
