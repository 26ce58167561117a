"""Running an experiment's learners as real mesh nodes instead of in process.

:class:`MeshBackend` is a :class:`~dtem.tools.experiments.common.Backend`: for
each run it starts one node per modality (through ``start``, given the params
file), feeds the steps with the lock-step :class:`dtem.mesh.feeder.Feeder`
(source clock, so the nodes compute :func:`dtem.core.fusion.run_fused`
exactly), collects every activity list the nodes publish, and turns them into
the events :mod:`dtem.tools.evaluate` scores. The final map statistics come
from each node's ``status``. The nodes are stopped by ``stop`` afterwards.
"""

from __future__ import annotations

import json
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from dtem.tools.evaluate import Event, EventHypothesis

from dtem import wire as w
from dtem.core import Params
from dtem.mesh import keys
from dtem.mesh.feeder import Feeder

from .common import Run, Step

__all__ = ["MeshBackend"]


class MeshBackend:
    """Runs through nodes on a mesh; ``transport`` is this process' session.

    ``start(modalities, params_file)`` starts the nodes and returns a handle
    once they are up; ``stop(handle)`` ends them.
    """

    def __init__(
        self,
        transport: Any,
        mesh: str,
        start: Callable[[Sequence[str], Path], Any],
        stop: Callable[[Any], None],
        *,
        timeout: float = 60.0,
    ) -> None:
        self.tp = transport
        self.mesh = mesh
        self.start = start
        self.stop = stop
        self.timeout = timeout
        self.steps_per_s: list[float] = []

    def run(self, params: Params, modalities: Sequence[str], steps: Iterable[Step]) -> Run:
        mods = sorted(modalities)
        lists: dict[str, list[w.ActivityList]] = {m: [] for m in mods}
        cond = threading.Condition()

        def on_list(s: Any) -> None:
            msg = w.decode(s.payload, (w.ActivityList,))
            with cond:
                if msg.modality in lists:
                    lists[msg.modality].append(msg)
                    cond.notify_all()

        with tempfile.TemporaryDirectory() as tmp:
            pfile = Path(tmp) / "params.json"
            pfile.write_text(json.dumps(params.model_dump()), encoding="utf-8")
            handle = self.start(mods, pfile)
            sub = self.tp.subscribe(keys.activity_all(self.mesh), on_list)
            try:
                feeder = Feeder(self.tp, self.mesh, mods, rate=None, timeout=self.timeout)
                try:
                    feeder.wait_ready(timeout=self.timeout)
                    t0 = time.perf_counter()
                    n = feeder.feed(steps)
                    wall = time.perf_counter() - t0
                    self.steps_per_s.append(n / max(wall, 1e-9))
                    want = {m: feeder.progress[m].lists for m in mods}
                finally:
                    feeder.close()
                with cond:  # every published list has reached us
                    if not cond.wait_for(
                        lambda: all(len(lists[m]) >= want[m] for m in mods), self.timeout
                    ):
                        got = {m: len(v) for m, v in lists.items()}
                        raise TimeoutError(f"activity lists: got {got}, want {want}")
                stats = {}
                for m in mods:
                    replies = [
                        r for r in self.tp.get(keys.status(self.mesh, m), timeout=10) if r.ok
                    ]
                    st = w.decode(replies[0].payload, (w.Status,))
                    stats[m] = dict(st.stats)
            finally:
                sub.close()
                self.stop(handle)
        events = {m: [_event(x) for x in sorted(lists[m], key=lambda x: x.seq)] for m in mods}
        return Run(events=events, stats=stats, wall=wall)


def _event(msg: w.ActivityList) -> Event:
    return Event(
        t=msg.t,
        modality=msg.modality,
        hypotheses=tuple(
            EventHypothesis(h.id, h.seq_id, h.activity, h.pose, h.sensors) for h in msg.hypotheses
        ),
        receptors=msg.receptors,
        continuity=msg.continuity if msg.continuity is not None else float("nan"),
    )
