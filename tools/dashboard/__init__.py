"""``dtem dashboard``: watch a mesh in Rerun.

Subscribes to ``dtem/M/**`` and logs, on the stream's clock (timeline ``t``,
seconds) and on each modality's event counter (``event``):

===============================  ==========================================================
entity                           what
===============================  ==========================================================
``/<mod>/graph``                 the map: receptors (at their creation pose when known,
                                 labelled with landmark names) and edges, fetched from the
                                 node's ``map`` queryable every ``--graph-every`` seconds
``/<mod>/graph/top``             the top hypothesis, highlighted
``/<mod>/activity/top1..3``      activity of the top hypotheses after each event
``/<mod>/confidence/top1..3``    their confidence (a verifying modality: what to act on)
``/<mod>/continuity``            continuity after each event
``/<mod>/counts/*``              receptors, edges, cross edges (from the node's status)
``/trajectory/path``             the robot's poses, when samples carry them
``/trajectory/<mod>/recognised`` the creation pose of the top hypothesis, and a line to it
``/trajectory/landmarks``        where landmarks were given
``/log``                         landmark inputs, recognitions, attached labels,
                                 predictions, bad messages
===============================  ==========================================================

with a default blueprint laying it out. ``--save FILE.rrd`` writes a recording;
``--serve`` starts Rerun's web viewer bound to 127.0.0.1 and streams to it;
``--spawn`` starts the native viewer (also on 127.0.0.1). The dashboard only
listens and asks: a bad message is counted and skipped, and whatever fails in
the dashboard never touches a node.
"""

from __future__ import annotations

# app (the Dashboard), rerun_log (recording, blueprint), viewer (the rerun
# executable), cli (dtem dashboard); the public names are re-exported here
from .app import Dashboard
from .cli import register
from .rerun_log import blueprint, recording
from .viewer import free_port, rerun_binary, start_viewer, wait_port

__all__ = [
    "Dashboard",
    "blueprint",
    "free_port",
    "recording",
    "register",
    "rerun_binary",
    "start_viewer",
    "wait_port",
]
