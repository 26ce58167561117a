"""Snapshot codec of the reference learner: plain msgpack, read field by field.

The reference learner used to pickle itself, and ``dtem node --reference``
restored whatever bytes the maps key held: unpickling runs code that the
bytes name, so whoever could put to that key could run code on the node's
host. Its snapshot is now one msgpack map of lists, numbers, strings and
None only (no extension types), and :func:`decode` builds every object
itself from fields it checks: types, ranges, and each index against the list
it points into (a negative index would silently wrap around in Python).

Layout::

    {"format": "dtem-reference", "version": 2,
     "params": <Params as JSON>, "modality": str,
     "learner": {"remote_index", "sample_dim", "last_time", "samples", "window"},
     "clusterer": {"centres": [[float]], "links": [[a, b, w]], "prev": int},
     "receptors": [[index, id, cls, seq_id, pose | None, mod, alpha, s, t, n,
                    sensors, [in edge], [out edge]]],
     "edges": [[src, dst, delta, sigma, omega, lam, tau]],
     "graph": {"n_local", "n_edges", "n_cross", "n", "H", "seq", "last_t",
               "imagined_in_row", "next_t", "next_expect", "act", "dream",
               "L", "next_dst", "bundle"}}

Errors: :class:`~.errors.SnapshotVersionError` for another format or
version (version 1 was the pickle: never read), :class:`~.errors.
CorruptSnapshotError` for anything else that is not such a map.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import msgpack
import numpy as np

from .errors import CorruptSnapshotError, SnapshotVersionError
from .params import Params

if TYPE_CHECKING:
    from .reference import ReferenceLearner, _Edge, _Receptor

__all__ = ["FORMAT", "VERSION", "decode", "encode"]

FORMAT = "dtem-reference"
VERSION = 2


def encode(lrn: ReferenceLearner) -> bytes:
    g = lrn._graph
    edges = [e for r in g.receptors for e in r.outs]
    eidx = {id(e): i for i, e in enumerate(edges)}

    def ri(r: _Receptor | None) -> int:
        return -1 if r is None else r.index

    clu = lrn._clusterer
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "params": lrn.params.model_dump(mode="json"),
        "modality": lrn.modality,
        "learner": {
            "remote_index": dict(lrn._remote_index),
            "sample_dim": lrn.sample_dim,
            "last_time": lrn.last_time,
            "samples": lrn.samples,
            "window": [w.tolist() for w in lrn._pre.state()],
        },
        "clusterer": {
            "centres": [c.tolist() for c in clu.centres],
            "links": [[a, b, w] for (a, b), w in clu.links.items()],
            "prev": clu.prev,
        },
        "receptors": [
            [
                r.index,
                r.id,
                r.cls,
                r.seq_id,
                None if r.pose is None else list(r.pose),
                r.mod,
                r.alpha,
                r.s,
                r.t,
                r.n,
                r.sensors,
                [eidx[id(e)] for e in r.ins],
                [eidx[id(e)] for e in r.outs],
            ]
            for r in g.receptors
        ],
        "edges": [
            [e.src.index, e.dst.index, e.delta, e.sigma, e.omega, e.lam, e.tau] for e in edges
        ],
        "graph": {
            "n_local": g.n_local,
            "n_edges": g.n_edges,
            "n_cross": g.n_cross,
            "n": g.n,
            "H": g.H,
            "seq": g.seq,
            "last_t": g.last_t,
            "imagined_in_row": g.imagined_in_row,
            "next_t": g.next_t,
            "next_expect": g.next_expect,
            "act": [ri(r) for r in g.act],
            "dream": [ri(r) for r in g.dream],
            "L": ri(g.L),
            "next_dst": ri(g.next_dst),
            "bundle": [[ri(r) for r in b] for b in g.bundle],
        },
    }
    return msgpack.packb(doc, use_bin_type=True)  # type: ignore[no-any-return]


# ------------------------------------------------------------------ reading
def _bad(field: str, what: str) -> CorruptSnapshotError:
    return CorruptSnapshotError(f"reference snapshot field {field} {what}")


def _map(v: object, field: str) -> dict[str, Any]:
    if not isinstance(v, dict):
        raise _bad(field, f"must be a map, got {type(v).__name__}")
    return v


def _list(v: object, field: str, length: int | None = None) -> list[Any]:
    if not isinstance(v, list) or (length is not None and len(v) != length):
        raise _bad(field, "must be a list" + ("" if length is None else f" of {length}"))
    return v


def _int(v: object, field: str, lo: int, hi: int) -> int:
    """An int in ``[lo, hi)``."""
    if not isinstance(v, int) or isinstance(v, bool) or not lo <= v < hi:
        raise _bad(field, f"must be an integer in [{lo}, {hi}), got {v!r}")
    return v


def _float(
    v: object, field: str, *, lo: float | None = None, hi: float | None = None, none: bool = False
) -> Any:
    """A float: any (inf and NaN too: no float indexes anything, and a map
    the learner wrote under extreme parameters may hold them), or NaN or one
    in ``[lo, hi]`` where the procedure keeps it there (a finite value out
    of it can make an exp's argument large and positive: OverflowError)."""
    if v is None and none:
        return None
    if not isinstance(v, float | int) or isinstance(v, bool):
        raise _bad(field, f"must be a number, got {type(v).__name__}")
    f = float(v)
    if (lo is not None and f < lo) or (hi is not None and f > hi):  # NaN passes
        raise _bad(field, f"must be in [{lo}, {hi}], got {f}")
    return f


def decode(data: bytes) -> ReferenceLearner:
    from .reference import ReferenceClusterer, ReferenceLearner, _Edge, _Graph

    if not isinstance(data, bytes | bytearray | memoryview):
        raise CorruptSnapshotError(f"snapshot must be bytes, got {type(data).__name__}")
    try:
        # no ext hook: an extension type is refused, never turned into an object
        doc = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types
        raise CorruptSnapshotError(f"not a reference snapshot (msgpack): {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise SnapshotVersionError("not a reference learner snapshot")
    if doc.get("version") != VERSION:
        raise SnapshotVersionError(
            f"reference snapshot version {doc.get('version')!r} is not readable "
            f"(reads version {VERSION})"
        )
    try:
        params = Params.model_validate(doc["params"])
        modality = doc["modality"]
        if not isinstance(modality, str) or not modality:
            raise _bad("modality", "must be a non-empty string")
        lrn = ReferenceLearner(params, modality=modality)
        _learner(lrn, _map(doc["learner"], "learner"))
        lrn._clusterer = _clusterer(
            ReferenceClusterer(params.modality(modality).clustering),
            _map(doc["clusterer"], "clusterer"),
            lrn.sample_dim is not None,
        )
        g = _Graph(params)
        recs = _receptors(_list(doc["receptors"], "receptors"), len(lrn._remote_index))
        edges = _edges(_list(doc["edges"], "edges"), recs, _Edge)
        _lists(recs, edges, _list(doc["receptors"], "receptors"))
        _graph(g, _map(doc["graph"], "graph"), recs, len(lrn._remote_index), params)
    except CorruptSnapshotError:
        raise
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        raise CorruptSnapshotError(f"reference snapshot content is damaged: {exc}") from exc
    lrn._graph = g
    return lrn


def _learner(lrn: ReferenceLearner, d: dict[str, Any]) -> None:
    idx = _map(d["remote_index"], "learner.remote_index")
    mods = lrn.params.max_modalities
    if sorted(_int(v, "learner.remote_index", 0, mods) for v in idx.values()) != list(
        range(len(idx))
    ) or not all(isinstance(k, str) and k for k in idx):
        raise _bad("learner.remote_index", "must number non-empty modality names 0, 1, ...")
    lrn._remote_index = dict(idx)
    sd = d["sample_dim"]
    lrn.sample_dim = None if sd is None else _int(sd, "learner.sample_dim", 1, 2**24)
    lrn.last_time = _float(d["last_time"], "learner.last_time", none=True)
    if lrn.last_time is not None and not math.isfinite(lrn.last_time):
        raise _bad("learner.last_time", "must be finite (an input's time)")
    lrn.samples = _int(d["samples"], "learner.samples", 0, 2**62 + 1)
    window = _list(d["window"], "learner.window")
    p = lrn.params.modality(lrn.modality).preprocess
    if len(window) > p.smooth:
        raise _bad("learner.window", f"holds {len(window)} vectors, more than smooth={p.smooth}")
    rows = [
        np.array([_float(x, "learner.window") for x in _list(w, "learner.window")]) for w in window
    ]
    lrn._pre.restore(rows)


def _clusterer(c: Any, d: dict[str, Any], dimmed: bool) -> Any:
    centres = _list(d["centres"], "clusterer.centres")
    dims = {len(_list(v, "clusterer.centres")) for v in centres}
    if len(dims) > 1 or (centres and (not dimmed or 0 in dims)):
        raise _bad("clusterer.centres", "must be vectors of one dimension, after a sample")
    c.centres = [
        np.array([_float(x, "clusterer.centres") for x in v], dtype=np.float64) for v in centres
    ]
    n = len(centres)
    links: dict[tuple[int, int], float] = {}
    for item in _list(d["links"], "clusterer.links"):
        a, b, w = _list(item, "clusterer.links", 3)
        a, b = _int(a, "clusterer.links", 0, n), _int(b, "clusterer.links", 0, n)
        if a >= b or (a, b) in links:
            raise _bad("clusterer.links", "must be distinct pairs (a, b) with a < b")
        links[(a, b)] = _float(w, "clusterer.links")
    c.links = links
    c.prev = _int(d["prev"], "clusterer.prev", -1, n)
    return c


def _receptors(rows: list[Any], mods: int) -> list[Any]:
    from .reference import _Receptor

    recs = []
    for i, row in enumerate(rows):
        f = f"receptors[{i}]"
        index, rid, cls, seq, pose, mod, alpha, s, t, n, sensors, _ins, _outs = _list(row, f, 13)
        _int(index, f + ".index", i, i + 1)
        mod = _int(mod, f + ".mod", -1, mods)
        if pose is not None:
            inf = math.inf  # poses are finite, as every input pose
            pose = tuple(
                _float(x, f + ".pose", lo=-inf, hi=inf) for x in _list(pose, f + ".pose", 3)
            )
            if not all(math.isfinite(c) for c in pose):
                raise _bad(f + ".pose", "must be finite")
        recs.append(
            _Receptor(
                index=i,
                id=_int(rid, f + ".id", 0, 2**31),
                cls=_int(cls, f + ".cls", 0 if mod < 0 else -1, 2**24 if mod < 0 else 0),
                seq_id=_int(seq, f + ".seq_id", 0, 2**31),
                pose=pose,
                mod=mod,
                alpha=_float(alpha, f + ".alpha", lo=0.0, hi=1.0),
                s=_float(s, f + ".s", lo=0.0, hi=1.0),
                t=_float(t, f + ".t"),
                n=_int(n, f + ".n", 0, 2**62),
                sensors=_int(sensors, f + ".sensors", 1, mods + 2),
            )
        )
    return recs


def _edges(rows: list[Any], recs: list[Any], edge: type[_Edge]) -> list[_Edge]:
    out = []
    for i, row in enumerate(rows):
        f = f"edges[{i}]"
        src, dst, *floats = _list(row, f, 7)
        a, b = recs[_int(src, f + ".src", 0, len(recs))], recs[_int(dst, f + ".dst", 0, len(recs))]
        if a is b or b.mod >= 0:
            raise _bad(f + ".dst", "must be a local receptor other than the source")
        delta, sigma, tau = (_float(x, f) for x in (floats[0], floats[1], floats[4]))
        # kept in [0, 1] by the procedure: out of it, an exp's argument turns
        # positive and Python's math.exp raises OverflowError
        omega, lam = (_float(x, f, lo=0.0, hi=1.0) for x in floats[2:4])
        if tau == 0.0:
            raise _bad(f + ".tau", "must not be 0 (the schedule divides by it)")
        if sigma == sigma and not 2.0 * sigma * sigma > 0.0:  # NaN passes, raising nothing
            raise _bad(f + ".sigma", "must be positive (an edge's activity divides by 2σ²)")
        out.append(edge(a, b, delta, sigma, omega, lam, tau))
    return out


def _lists(recs: list[Any], edges: list[Any], rows: list[Any]) -> None:
    """Each edge in its source's outputs and its target's inputs, once each."""
    seen_in, seen_out = [0] * len(edges), [0] * len(edges)
    for r, row in zip(recs, rows, strict=True):
        f = f"receptors[{r.index}]"
        ins = [_int(i, f + ".ins", 0, len(edges)) for i in _list(row[11], f + ".ins")]
        outs = [_int(i, f + ".outs", 0, len(edges)) for i in _list(row[12], f + ".outs")]
        r.ins, r.outs = [edges[i] for i in ins], [edges[i] for i in outs]
        if any(e.dst is not r for e in r.ins) or any(e.src is not r for e in r.outs):
            raise _bad(f + ".ins", "or .outs holds an edge of another receptor")
        for i in ins:
            seen_in[i] += 1
        for i in outs:
            seen_out[i] += 1
    if any(c != 1 for c in seen_in) or any(c != 1 for c in seen_out):
        raise _bad("receptors", "must list every edge once as an input and once as an output")


def _graph(g: Any, d: dict[str, Any], recs: list[Any], mods: int, params: Params) -> None:
    n = len(recs)

    def rec(v: object, field: str, *, local: bool = True) -> Any:
        i = _int(v, field, -1, n)
        if i >= 0 and local and recs[i].mod >= 0:
            raise _bad(field, f"names receptor {i}, a mirror")
        return None if i < 0 else recs[i]

    g.receptors = recs
    g.mirrors = [{} for _ in range(mods)]
    for r in recs:
        if r.mod < 0:
            g.by_class.setdefault(r.cls, []).append(r)
        elif r.id in g.mirrors[r.mod]:
            raise _bad(f"receptors[{r.index}].id", "repeats a mirror's remote id")
        else:
            g.mirrors[r.mod][r.id] = r
    n_local = sum(r.mod < 0 for r in recs)
    if [r.id for r in recs if r.mod < 0] != list(range(n_local)):
        raise _bad("receptors", "local ids must be 0, 1, ... in order")
    g.n_local = _int(d["n_local"], "graph.n_local", n_local, n_local + 1)
    g.n_edges = _int(d["n_edges"], "graph.n_edges", 0, 2**62)
    g.n_cross = _int(d["n_cross"], "graph.n_cross", 0, 2**62)
    g.n = _int(d["n"], "graph.n", 0, 2**62 + 1)
    if any(r.n > g.n for r in recs):  # else a firing energy's exp overflows
        raise _bad("receptors", "count more events than graph.n")
    g.H = _float(d["H"], "graph.H", lo=0.0, hi=1.0)
    g.seq = _int(d["seq"], "graph.seq", 0, 2**31)
    g.last_t = _float(d["last_t"], "graph.last_t")
    g.imagined_in_row = _int(
        d["imagined_in_row"], "graph.imagined_in_row", 0, params.max_imagined + 1
    )
    g.next_t = _float(d["next_t"], "graph.next_t", none=True)
    g.next_expect = _float(d["next_expect"], "graph.next_expect", none=True)
    act = _list(d["act"], "graph.act")
    dream = _list(d["dream"], "graph.dream")
    if len(act) > params.m_keep or len(dream) > params.max_imagined + 1:
        raise _bad("graph.act", "or graph.dream is longer than the parameters allow")
    g.act = [rec(i, "graph.act") for i in act]
    g.dream = [rec(i, "graph.dream") for i in dream]
    if None in g.act or None in g.dream:
        raise _bad("graph.act", "or graph.dream names no receptor (-1)")
    g.L = rec(d["L"], "graph.L")
    g.next_dst = rec(d["next_dst"], "graph.next_dst")
    if not (g.next_t is None) == (g.next_expect is None) == (g.next_dst is None):
        raise _bad("graph.next_t", "next_expect and next_dst must be set together, or none")
    bundle = _list(d["bundle"], "graph.bundle")
    if len(bundle) != mods:  # a list for each modality heard, made with its mirrors
        raise _bad("graph.bundle", f"has lists of {len(bundle)} modalities, {mods} known")
    g.bundle = []
    for m, b in enumerate(bundle):
        entries = [rec(i, f"graph.bundle[{m}]", local=False) for i in _list(b, "graph.bundle")]
        if len(entries) > params.bundle or any(r is None or r.mod != m for r in entries):
            raise _bad(f"graph.bundle[{m}]", f"must hold mirrors of modality {m} only")
        g.bundle.append(entries)
