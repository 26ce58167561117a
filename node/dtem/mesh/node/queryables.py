"""A node's two queryables: its live map (``dtem/<m>/<mod>/map``) and its
status (``dtem/<m>/<mod>/status``). Queries are answered on the learner
thread, like everything that reads the learner."""

from __future__ import annotations

import json
import logging
from collections.abc import Callable

from dtem import wire as w

from ..transport import IncomingQuery
from .config import LearnerLike

__all__ = ["answer", "answer_map"]

log = logging.getLogger("dtem.mesh.node")


def answer(q: IncomingQuery, fn: Callable[[IncomingQuery], None]) -> None:
    """Run ``fn(q)``, turning its failure into an error reply; always finish."""
    try:
        fn(q)
    except Exception as exc:  # a bad query must not stop the node
        log.warning("query %s failed: %s", q.key, exc)
        q.reply_err(str(exc).encode())
    finally:
        q.finish()


def answer_map(
    q: IncomingQuery,
    key: str,
    lrn: LearnerLike,
    *,
    modality: str,
    t: float | None,
    snapshot: Callable[[], w.Snapshot],
    put_snapshot: Callable[[], w.Snapshot],
) -> None:
    """Reply to a map query on ``key``: ``?snapshot=put`` puts one to storage
    and returns it; ``?format=`` ``snapshot`` (default), ``summary``,
    ``graphml`` or ``json``."""
    fmt = q.params.get("format", "snapshot")
    if "snapshot" in q.params and q.params["snapshot"] in ("put", "1", "true", ""):
        q.reply(key, w.encode(put_snapshot()))
        return
    if fmt == "snapshot":
        q.reply(key, w.encode(snapshot()))
    elif fmt == "summary":
        st = dict(lrn.stats())
        q.reply(key, w.encode(w.MapSummary(modality=modality, t=t, stats=st)))
    elif fmt == "graphml":
        q.reply(key, lrn.to_graphml().encode())
    elif fmt == "json":
        q.reply(key, json.dumps(lrn.to_json()).encode())
    else:
        q.reply_err(f"unknown format {fmt!r}: snapshot, summary, graphml, json".encode())
