"""The learner of one mapper node: preprocessing → clustering → event graph.

A pure function of its input stream: no clock, no randomness, no I/O. The
numba kernels in :mod:`.clustering` and :mod:`.graph` do the work; this class
validates inputs (raising :mod:`.errors` exceptions before any state changes),
grows storage, and turns kernel outputs into :class:`~.types.Update` values.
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
from .errors import InvalidRemoteError, InvalidSampleError, ParamsError
from .inputs import MAX_CLASS, check_event, check_pose, check_remote, check_time
from .params import Params
from .preprocess import Preprocessor, check_sample
from .recognition import KeyframeStore, Recognizer
from .state import LearnerState, RecognitionState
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
        cluster = self._cluster_members(y, u.cls, rec.p.cluster_members)
        found = rec.step(u.t, ranges, wave, cluster, u.created)
        sensors = {h.id: h.sensors for h in u.hypotheses}
        st, at, rpose = self._g, self._local_at, self._rec_pose
        hyps = []
        for c in found[: self._m_pub]:
            i = at[c.receptor]
            hyps.append(
                Hypothesis(
                    c.receptor,
                    int(st.ri[g.RI_SEQ, i]),
                    c.activity,
                    rpose[i],
                    sensors.get(c.receptor, 1),
                    c.confidence,
                    c.verified,
                    c.offset,
                )
            )
        v = u.values()
        return Update.of((*v[:4], tuple(hyps), *v[5:]))

    def _cluster_members(self, y: np.ndarray, k: int, want: int) -> list[int]:
        """Local ids of up to ``want`` receptors of class ``k`` and then of the
        nearest other classes with receptors, newest first within a class."""
        if want <= 0:
            return []
        st, p = self._g, self.params
        counts = st.cls_tab[g.CT_COUNT]
        radius = self._clusterer.p.radius
        near, _ = self._clusterer.nearest(y, k, p.nearby_radii * radius, counts, want)
        out: list[int] = []
        for c in [k, *near.tolist()]:
            if c >= counts.shape[0]:
                continue
            start = int(st.cls_tab[g.CT_START, c])
            for j in range(start + int(counts[c]) - 1, start - 1, -1):
                out.append(int(st.ri[g.RI_ID, st.members[j]]))
                if len(out) == want:
                    return out
        return out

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
            self._nearby(y, k, t, out_i, out_f)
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

    def _nearby(
        self, y: np.ndarray, k: int, t: float, out_i: np.ndarray, out_f: np.ndarray
    ) -> None:
        """Nearby answers for an event that left no hypothesis (docs/algorithm.md)."""
        p, st = self.params, self._g
        radius = self._clusterer.p.radius
        near_k, near_d = self._clusterer.nearest(
            y, k, p.nearby_radii * radius, st.cls_tab[g.CT_COUNT], p.nearby_clusters
        )
        if near_k.size:
            g.nearby_kernel(
                st.rf, st.ri, st.ef, st.ei, st.cls_tab, st.members, st.pf, st.pi, t,
                near_k, near_d, radius, p.nearby_damping, out_i, out_f,
            )  # fmt: skip

    def feed_events(
        self, t: object, cls: object, similarity: object, pose: object = None
    ) -> list[Update]:
        """Feed many events at once: ``t``, ``cls``, ``similarity`` of shape ``(n,)``,
        ``pose`` None or ``(n, 3)``. One kernel call for the batch (plus one per
        storage doubling). The whole batch is validated before any is fed."""
        ts = np.ascontiguousarray(t, dtype=np.float64).reshape(-1)
        n = ts.size
        try:
            ks_raw = np.asarray(cls)
            ks = ks_raw.astype(np.int64).reshape(-1)
            ss = np.ascontiguousarray(similarity, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InvalidSampleError(f"events are not numeric: {exc}") from exc
        if ks.size != n or ss.size != n:
            raise InvalidSampleError(
                f"t, cls, similarity differ in length: {n}, {ks.size}, {ss.size}"
            )
        if n == 0:
            return []
        if not np.all(np.isfinite(ts)):
            raise InvalidSampleError("event times must be finite")
        prev = ts[0] if self.last_time is None else self.last_time
        if ts[0] < prev or np.any(np.diff(ts) < 0):
            from .errors import TimeOrderError

            raise TimeOrderError("event times must not go backwards")
        if not np.array_equal(ks, ks_raw.reshape(-1)) or ks.min() < 0 or ks.max() > MAX_CLASS:
            raise InvalidSampleError(f"event classes must be integers in [0, {MAX_CLASS}]")
        if not np.all((ss >= 0.0) & (ss <= 1.0)):
            raise InvalidSampleError("similarities must be in [0, 1]")
        if pose is None:
            poses: list[Pose | None] = [None] * n
            has = np.zeros(n, dtype=np.int64)
        else:
            pa = np.ascontiguousarray(pose, dtype=np.float64)
            if pa.shape != (n, 3) or not np.all(np.isfinite(pa)):
                raise InvalidSampleError(f"poses must be finite with shape ({n}, 3)")
            poses = [(a, b, c) for a, b, c in pa.tolist()]
            has = np.ones(n, dtype=np.int64)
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
        index = self._local_at[receptor]
        mods = self.remote_modalities
        out: list[tuple[str, int, float]] = []
        e = int(st.ri[g.RI_FIRST_IN, index])
        while e >= 0:
            src = int(st.ei[g.EI_SRC, e])
            mod = int(st.ri[g.RI_MOD, src])
            if mod >= 0:
                out.append((mods[mod], int(st.ri[g.RI_ID, src]), float(st.ef[g.EF_OMEGA, e])))
            e = int(st.ei[g.EI_NEXT_IN, e])
        return sorted(out, key=lambda c: -c[2])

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
        born = None if rec is None else rec.born
        if born is None or not 0 <= receptor < born.size or np.isnan(born[receptor]):
            return [receptor]
        t0 = float(born[receptor])
        near: list[tuple[float, int]] = []
        for step in (-1, 1):  # ids are in creation order: walk out both ways
            r = receptor + step
            while 0 <= r < born.size and abs(float(born[r]) - t0) <= within:
                near.append((abs(float(born[r]) - t0), r))
                r += step
        return [receptor, *(r for _, r in sorted(near))]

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
        st = self._g
        nrec, hwm = st.n_receptors, int(st.gs[g.G_HWM])
        rf, ri = st.receptor_fields(nrec)
        ef, ei = st.edge_fields(hwm)
        arrays: dict[str, np.ndarray] = {
            "rf": np.vstack((rf, self._pose_rows())),
            "ri": ri,
            "ef": ef,
            "ei": ei,
            "gs": st.gs,
            "gf": st.gf,
        }
        for name, a in self._clusterer.arrays().items():
            arrays["clu_" + name] = a
        window = self._pre.state()
        arrays["pre_window"] = np.array(window) if window else np.zeros((0, 0))
        rec, recognition = self._recognizer, None
        if rec is not None:
            kf = rec.keyframes
            recognition = RecognitionState(
                None if kf is None else kf.arrays(),
                None if kf is None else kf.beams,
                rec.born,
                list(rec.track),
            )
        return LearnerState(
            modality=self.modality,
            params=self.params,
            arrays=arrays,
            remote_index=dict(self._remote_index),
            sample_dim=self.sample_dim,
            clusterer_dim=self._clusterer.dim,
            last_time=self.last_time,
            samples=self.samples,
            counts=self.stats(),
            recognition=recognition,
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
        clu = {k[4:]: v for k, v in arrays.items() if k.startswith("clu_")}
        lrn._clusterer = Clusterer.from_arrays(
            state.params.modality(state.modality).clustering, state.clusterer_dim, clu
        )
        window = arrays["pre_window"]
        lrn._pre.restore(list(window) if window.size else [])
        lrn._remote_index = dict(state.remote_index)
        lrn.sample_dim = state.sample_dim
        lrn.last_time = state.last_time
        lrn.samples = state.samples
        rec, saved = lrn._recognizer, state.recognition
        if rec is not None and saved is not None:  # else an older map, or no verifying
            rec.born, rec.track = saved.born.copy(), list(saved.track)
            if saved.keyframes is not None and saved.beams is not None:
                rec.keyframes = KeyframeStore.from_arrays(
                    saved.beams, rec.p.max_keyframes, saved.keyframes
                )
        lrn._index(arrays["rf"][len(g.SNAPSHOT_RF) :])
        return lrn

    def _index(self, poses: np.ndarray) -> None:
        """The Python-side indexes (mirrors, creation poses) from the arrays."""
        st = self._g
        n = st.n_receptors
        mod, ids = st.ri[g.RI_MOD, :n], st.ri[g.RI_ID, :n]
        mirrors = np.flatnonzero(mod >= 0)
        self._mirror_of = dict(
            zip(
                zip(mod[mirrors].tolist(), ids[mirrors].tolist(), strict=True),
                mirrors.tolist(),
                strict=True,
            )
        )
        self._local_at = np.flatnonzero(mod < 0).tolist()  # ids are dense, in order
        rec_pose: list[Pose | None] = [None] * n
        with_pose = np.flatnonzero((st.ri[g.RI_HASPOSE, :n] == 1) & (mod < 0))
        for i, p in zip(with_pose.tolist(), poses[:, with_pose].T.tolist(), strict=True):
            rec_pose[i] = (p[0], p[1], p[2])
        self._rec_pose = rec_pose

    def _pose_rows(self) -> np.ndarray:
        """Creation poses as the snapshot's three receptor rows (0 where none)."""
        st, n = self._g, self._g.n_receptors
        rows = np.zeros((n, 3))
        with_pose = np.flatnonzero(st.ri[g.RI_HASPOSE, :n] == 1).tolist()
        if with_pose:
            rows[with_pose] = [self._rec_pose[i] for i in with_pose]
        return rows.T
