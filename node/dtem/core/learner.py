"""The learner of one mapper node: preprocessing → clustering → event graph.

A pure function of its input stream: no clock, no randomness, no I/O. The
numba kernels in :mod:`.clustering` and :mod:`.graph` do the work; this class
validates inputs (raising :mod:`.errors` exceptions before any state changes),
grows storage, and turns kernel outputs into :class:`~.types.Update` values.
The input checks are in :mod:`.inputs`, the receptors as places (nearby
answers, verified revisits, landmark association) in :mod:`.places`, the
conversion to and from a :class:`~.state.LearnerState` in :mod:`.learner_state`.
Growth beyond 2**31 receptors or edges (int32 indices; far beyond any
machine's memory) raises OverflowError instead of wrapping indices around.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import repeat
from typing import Any

import numpy as np

from . import graph as g
from .clustering import Clusterer
from .errors import InvalidRemoteError, ParamsError
from .inputs import check_event, check_events, check_pose, check_remote, check_time
from .learner_state import clusterer_of, receptor_indexes, state_arrays, window_of
from .params import Params
from .places import (
    cluster_members,
    cross_inputs,
    nearby_answers,
    place_receptors,
    verified_update,
)
from .preprocess import Preprocessor, check_sample, check_samples
from .recognition import Recognizer
from .state import LearnerState
from .types import Hypothesis, Pose, Prediction, RemoteHypothesis, Update
from .updates import Batch, new_hypothesis, prediction, predictions

__all__ = ["Learner"]


class Learner:
    """Clustering plus temporal event graph for one modality.

    Parameters
    ----------
    params
        All parameters; ``params.modality(modality)`` picks preprocessing and
        clustering for this modality.
    modality
        Name of the modality this learner maps (e.g. ``"laser_left"``).
    """

    def __init__(self, params: Params | None = None, *, modality: str) -> None:
        if not isinstance(modality, str) or not modality:
            raise ParamsError(f"modality must be a non-empty string, got {modality!r}")
        self.params = params or Params()
        self.modality = modality
        mp = self.params.modality(modality)
        self._pre = Preprocessor(mp.preprocess)
        self._clusterer = Clusterer(mp.clustering)
        self._recognizer = None if mp.recognition is None else Recognizer(mp.recognition)
        self._g = g.GraphStore(self.params)
        self._remote_index: dict[str, int] = {}
        self._mirror_of: dict[tuple[int, int], int] = {}  # (mod, remote id) -> index
        self._local_at: list[int] = []  # local receptor id -> storage index
        self._rec_pose: list[Pose | None] = []  # creation pose by storage index
        self._nearby_on = self.params.nearby_clusters > 0
        self._m_pub = self.params.m_pub
        self.sample_dim: int | None = None
        self.last_time: float | None = None
        self.samples = 0
        self._wi, self._wf = self._g.out_layout()
        # where each hypothesis field starts in an output row (graph.H_*)
        self._hyp_at = tuple(
            g.OI_FIXED + h * self._m_pub
            for h in (g.H_ROW, g.H_SENSORS, g.H_ID, g.H_SEQ, g.H_HASPOSE)
        )
        # the per-call path's output rows
        self._one = (np.zeros(self._wi, dtype=np.int64), np.zeros(self._wf))

    # ------------------------------------------------------------- inputs
    @property
    def next_anticipation(self) -> float | None:
        """Time of the next anticipated event, or None."""
        if self._g.gs[g.G_NEXT_DST] < 0:
            return None
        return float(self._g.gf[g.GF_NEXT_T])

    def feed_sample(self, t: float, x: object, pose: Pose | None = None) -> Update | None:
        """Cluster one raw sample; return the event's update, or None if no event.

        ``x`` has shape ``(d,)``; ``d`` is fixed by the first sample. A
        verifying modality also returns an Update without an event when the
        view changed (similarity 0, the map unchanged: :meth:`_view_change`).
        """
        tf = check_time(t, self.last_time)
        arr = check_sample(x, self.sample_dim)
        v = self._pre.transform(arr)
        pose = check_pose(pose)
        self.sample_dim = arr.size
        return self._learn_sample(tf, arr, v, pose)

    def feed_samples(self, t: object, x: object, pose: object = None) -> list[Update]:
        """Feed consecutive samples at once: ``t`` of shape ``(n,)``, ``x`` of
        shape ``(n, d)``, ``pose`` None or ``(n, 3)``. Returns the updates
        :meth:`feed_sample` would return row by row (the Nones left out), and
        learns the same map; but the whole batch is checked and preprocessed
        before any row is learned, so a bad batch raises and changes nothing."""
        ts, xs, poses = check_samples(t, x, pose, self.sample_dim, self.last_time)
        vs = [self._pre.transform(row) for row in xs]  # may refuse a row: before any is learned
        if ts:
            self.sample_dim = xs.shape[1]
        out = []
        for tf, arr, v, p in zip(ts, xs, vs, poses, strict=True):
            u = self._learn_sample(tf, arr, v, p)
            if u is not None:
                out.append(u)
        return out

    def _learn_sample(
        self, tf: float, arr: np.ndarray, v: np.ndarray, pose: Pose | None
    ) -> Update | None:
        """One checked sample ``arr`` (preprocessed: ``v``) into the map."""
        self.samples += 1
        self.last_time = tf
        y = self._pre.push(v)
        ev = self._clusterer.step(y)
        if self._recognizer is None:
            return None if ev is None else self._run_one(tf, ev[0], ev[1], pose, y)
        if ev is None:
            return self._view_change(tf, arr, y, pose)
        return self._recognise(self._run_one(tf, ev[0], ev[1], pose, y), arr, y)

    def _view_change(
        self, t: float, ranges: np.ndarray, y: np.ndarray, pose: Pose | None
    ) -> Update | None:
        """A sample without an event whose scan no longer verifies the place
        confirmed last (the robot turned on the spot: a range quantile does
        not see it) answers anew, from its own scan: an Update with no event
        (similarity 0, the map unchanged; docs/algorithm.md change 8)."""
        rec = self._recognizer
        assert rec is not None
        if rec.still_there(ranges):
            return None
        gs = self._g.gs
        u = Update.of(
            (t, self._clusterer.current, 0.0, pose, (), float(self._g.gf[g.GF_H]), None,
             int(gs[g.G_NLOCAL]), int(gs[g.G_NEDGES]), ())
        )  # fmt: skip
        return self._recognise(u, ranges, y)

    def _recognise(self, u: Update, ranges: np.ndarray, y: np.ndarray) -> Update:
        """The event's list replaced by its verified revisit candidates (change 6)."""
        rec = self._recognizer
        assert rec is not None
        wave = [(h.id, h.activity) for h in u.hypotheses]
        cluster = cluster_members(
            self._g, self._clusterer, self.params.nearby_radii, y, u.cls, rec.p.cluster_members
        )
        found = rec.step(u.t, ranges, wave, cluster, u.created)
        return verified_update(u, found, self._g, self._local_at, self._rec_pose, self._m_pub)

    def feed_event(self, t: float, cls: int, similarity: float, pose: Pose | None = None) -> Update:
        """Feed one pre-computed event (a cluster transition)."""
        tf, k, s, ps = check_event(t, cls, similarity, pose, self.last_time)
        self.last_time = tf
        return self._run_one(tf, k, s, ps)

    def _run_one(
        self, t: float, k: int, s: float, pose: Pose | None, y: np.ndarray | None = None
    ) -> Update:
        """One event through preallocated one-row buffers (the per-call path).

        The kernel checks the room it needs and returns 0 when it lacks any;
        only then does Python look at capacities. ``y``, the clustered vector
        of a sample's event, allows nearby answers. The Update is built here,
        in one frame: at ~10 µs a call, every Python call counts.
        """
        st = self._g
        out_i, out_f = self._one
        has = 0 if pose is None else 1
        while not g.feed_one_kernel(*st.arrays(), t, k, s, has, out_i, out_f):
            st.grow(max_cls=k)
        row, frow = out_i.tolist(), out_f.tolist()
        if y is not None and row[g.OI_NHYP] == 0 and self._nearby_on:
            nearby_answers(st, self._clusterer, self.params, y, k, t, out_i, out_f)
            row, frow = out_i.tolist(), out_f.tolist()
        rpose = self._rec_pose
        created = row[g.OI_CREATED]
        created_id = None
        if created >= 0:  # the kernel's new receptor: the next storage index
            created_id = len(self._local_at)  # local ids are dense, in order
            self._local_at.append(created)
            rpose.append(pose)
        hr, hs, hid, hseq, hpose = self._hyp_at
        ha = g.OF_FIXED
        hyps = []
        for j in range(row[g.OI_NHYP]):
            p = rpose[row[hr + j]] if row[hpose + j] else None  # a lookup only if there is one
            a = frow[ha + j]
            hyps.append(
                new_hypothesis((row[hid + j], row[hseq + j], a, p, row[hs + j], a, False, None))
            )
        return Update.of(
            (
                t,
                k,
                s,
                pose,
                tuple(hyps),
                frow[g.OF_H],
                created_id,
                row[g.OI_RECEPTORS],
                row[g.OI_EDGES],
                predictions(st.ri, self._m_pub, row, frow) if row[g.OI_NPRED] else (),
            )
        )

    def feed_events(
        self, t: object, cls: object, similarity: object, pose: object = None
    ) -> list[Update]:
        """Feed many events at once: ``t``, ``cls``, ``similarity`` of shape ``(n,)``,
        ``pose`` None or ``(n, 3)``. One kernel call for the batch (plus one per
        storage doubling). The whole batch is validated before any is fed."""
        ts, ks, ss, poses, has = check_events(t, cls, similarity, pose, self.last_time)
        if ts.size == 0:
            return []
        self.last_time = float(ts[-1])
        return self._run(ts, ks, ss, poses, has)

    def _run(
        self,
        ts: np.ndarray,
        ks: np.ndarray,
        ss: np.ndarray,
        poses: list[Pose | None],
        has: np.ndarray,
    ) -> list[Update]:
        st = self._g
        n = ts.size
        out_i = np.empty((n, self._wi), dtype=np.int64)
        out_f = np.empty((n, self._wf), dtype=np.float64)
        st.ensure(max_cls=int(ks.max()))
        first_new = st.n_receptors
        done = 0
        while True:
            done += int(
                g.feed_events_kernel(
                    *st.arrays(),
                    ts[done:],
                    ks[done:],
                    ss[done:],
                    has[done:],
                    out_i[done:],
                    out_f[done:],
                )
            )
            if done == n:
                break
            st.grow()
        # receptors the kernel created are consecutive, in event order
        if st.n_receptors > first_new:
            self._local_at += range(first_new, st.n_receptors)
            if has[0]:  # poses were given (for every event)
                made = np.flatnonzero(out_i[:, g.OI_CREATED] >= 0).tolist()
                self._rec_pose += map(poses.__getitem__, made)
            else:
                self._rec_pose += repeat(None, st.n_receptors - first_new)
        return Batch(st, self._rec_pose, ts, ks, ss, poses, out_i, out_f).updates()

    def feed_remote(
        self,
        modality: str,
        hypotheses: Sequence[RemoteHypothesis | Hypothesis],
        t: float | None = None,
    ) -> None:
        """Another modality's activity list → its mirror receptors (ALGORITHM §5).

        ``t`` is the time of the remote event (shared clock) or of receipt;
        by default the time of this learner's last input.
        """
        hyps, tl = check_remote(modality, self.modality, hypotheses, t, self.last_time)
        mod = self._remote_index.get(modality)
        if mod is None:
            if len(self._remote_index) >= self.params.max_modalities:
                raise InvalidRemoteError(
                    f"too many remote modalities (max {self.params.max_modalities})"
                )
            mod = self._remote_index[modality] = len(self._remote_index)
            self._g.gs[g.G_NMODS] = len(self._remote_index)
        made = self._g.feed_mirrors(mod, hyps, tl, self._mirror_of)
        self._rec_pose += repeat(None, made)  # kept aligned with storage rows

    def anticipate(self, now: float) -> Prediction | None:
        """Imagine the earliest anticipated event due before ``now`` (ALGORITHM §4).

        Returns its prediction, or None when nothing is due; call until None.
        """
        tf = check_time(now, None)
        st = self._g
        due, ta, r, act, kept = g.anticipate_kernel(
            st.rf, st.ri, st.ef, st.ei, st.gs, st.gf, st.pf, st.pi, st.xmax, tf
        )
        if not due:
            return None
        return prediction(st.ri, float(ta), int(r), float(act), bool(kept))

    # ------------------------------------------------------------- output
    def cross_inputs(self, receptor: int) -> list[tuple[str, int, float]]:
        """Cross edges into local receptor ``receptor`` (an id), as
        ``(remote modality, remote receptor id, weight ω)``, strongest first.

        With a landmark modality this is the receptor's landmark association
        (ALGORITHM §6): the remote ids name that modality's receptors.
        """
        st = self._g
        if not 0 <= receptor < int(st.gs[g.G_NLOCAL]):
            raise InvalidRemoteError(f"no local receptor {receptor}")
        return cross_inputs(st, self._local_at[receptor], self.remote_modalities)

    def seq_of(self, receptor: int) -> int:
        """The sequence id of local receptor ``receptor``."""
        if not 0 <= receptor < len(self._local_at):
            raise InvalidRemoteError(f"no local receptor {receptor}")
        return int(self._g.ri[g.RI_SEQ, self._local_at[receptor]])

    def place_receptors(self, receptor: int, within: float) -> list[int]:
        """Local receptor ``receptor`` and those created within ``within``
        seconds of it, nearest in time first (ties: the earlier): the
        receptors that stand for the same stretch of the robot's path. Only
        ``receptor`` itself where creation times are unknown (a modality
        without keyframes, or receptors older than them)."""
        rec = self._recognizer
        return place_receptors(None if rec is None else rec.born, receptor, within)

    def reserve(self, events: int) -> None:
        """Make room for ``events`` more events, so that storage does not grow
        while they run. Growth doubles the map's arrays and copies them (at 1M
        receptors a pause of a few tenths of a second, docs/performance.md); a
        replay or a node that knows what is coming can pay for it up front.
        The map and every result stay the same."""
        if not isinstance(events, int) or isinstance(events, bool) or events < 0:
            raise ParamsError(f"events must be a non-negative int, got {events!r}")
        st = self._g
        st.ensure(receptors=events, edges=st.edges_per_event() * events)

    def stats(self) -> dict[str, int]:
        gs = self._g.gs
        return {
            "receptors": int(gs[g.G_NLOCAL]),
            "mirrors": int(gs[g.G_NREC] - gs[g.G_NLOCAL]),
            "edges": int(gs[g.G_NEDGES]),
            "cross_edges": int(gs[g.G_NCROSS]),
            "clusters": self._clusterer.n_centres,
            "events": int(gs[g.G_N]),
            "samples": self.samples,
        }

    @property
    def keyframe_count(self) -> int:
        """Receptors that keep their scan (0 where the modality verifies nothing)."""
        rec = self._recognizer
        return 0 if rec is None or rec.keyframes is None else len(rec.keyframes)

    @property
    def remote_modalities(self) -> list[str]:
        """Remote modalities in the order they were first heard."""
        return sorted(self._remote_index, key=self._remote_index.__getitem__)

    def to_bytes(self) -> bytes:
        """The whole state as one msgpack snapshot (see :mod:`.snapshot`)."""
        from .snapshot import encode

        return encode(self.state())

    @classmethod
    def from_bytes(cls, data: bytes) -> Learner:
        """Restore a learner from :meth:`to_bytes`; bit for bit the same state."""
        from .snapshot import damage_is_corruption, decode

        state = decode(data)
        with damage_is_corruption():
            return cls.from_state(state)

    def to_json(self) -> dict[str, Any]:
        """The map as JSON-ready receptors, edges and cross edges."""
        from .export import map_json

        return map_json(self.state())

    def to_graphml(self) -> str:
        """The map as GraphML (loadable by networkx)."""
        from .export import map_graphml

        return map_graphml(self.state())

    # ------------------------------------------------------------- state
    def state(self) -> LearnerState:
        """The learner as plain arrays and scalars (:mod:`.state`), in the
        snapshot's layout. It shares memory with the learner: read it before
        the next input."""
        rec = self._recognizer
        return LearnerState(
            modality=self.modality,
            params=self.params,
            arrays=state_arrays(self._g, self._rec_pose, self._clusterer, self._pre),
            remote_index=dict(self._remote_index),
            sample_dim=self.sample_dim,
            clusterer_dim=self._clusterer.dim,
            last_time=self.last_time,
            samples=self.samples,
            counts=self.stats(),
            recognition=None if rec is None else rec.state(),
        )

    @classmethod
    def from_state(cls, state: LearnerState) -> Learner:
        """The learner whose :meth:`state` is ``state`` (copied, not shared).
        ``state`` is trusted: one from a snapshot is checked by :mod:`.snapshot`
        first. Raises :class:`~.errors.CorruptSnapshotError` where its arrays
        disagree with each other or with its parameters."""
        lrn = cls(state.params, modality=state.modality)
        arrays = state.arrays
        lrn._g.restore(arrays, members_counted=state.members_counted)
        lrn._clusterer = clusterer_of(state)
        lrn._pre.restore(window_of(state))
        lrn._remote_index = dict(state.remote_index)
        lrn.sample_dim = state.sample_dim
        lrn.last_time = state.last_time
        lrn.samples = state.samples
        rec, saved = lrn._recognizer, state.recognition
        if rec is not None and saved is not None:  # else an older map, or no verifying
            rec.restore(saved)
        lrn._mirror_of, lrn._local_at, lrn._rec_pose = receptor_indexes(
            lrn._g, arrays["rf"][len(g.SNAPSHOT_RF) :]
        )
        return lrn
