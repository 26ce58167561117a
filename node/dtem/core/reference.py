"""The oracle: ALGORITHM.md written as plain Python objects, line by line.

Slow and obviously correct; :class:`dtem.core.Learner` must give the same
``Update`` for every event (within 1e-9). Section numbers below are those of
ALGORITHM.md. Choices the page leaves open are marked *(reconstructed)* and
listed in ``docs/algorithm.md``; the numba kernels make the same choices.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidRemoteError
from .inputs import check_event, check_remote, check_time
from .params import ClusteringParams, Params
from .preprocess import Preprocessor, check_sample, check_samples
from .types import Hypothesis, Pose, Prediction, RemoteHypothesis, Update

__all__ = ["ReferenceClusterer", "ReferenceLearner"]

F64 = NDArray[np.float64]


# --------------------------------------------------------------------------- §2
class ReferenceClusterer:
    """Growing online clustering; one winner per sample, an event on a change."""

    def __init__(self, p: ClusteringParams) -> None:
        self.p = p
        self.centres: list[F64] = []
        self.links: dict[tuple[int, int], float] = {}  # key (min, max)
        self.prev: int = -1  # winner of the last event

    def _linked(self, i: int) -> list[int]:
        return sorted(b if a == i else a for (a, b) in self.links if i in (a, b))

    def step(self, y: F64) -> tuple[int, float] | None:
        """Cluster one vector; return ``(cls, similarity)`` on an event, else None."""
        p = self.p
        if not self.centres:
            self.centres.append(y.copy())
            return self._emit(0, 0.0)
        dist = [float(np.sqrt(np.sum((c - y) ** 2))) for c in self.centres]
        order = sorted(range(len(dist)), key=lambda i: (dist[i], i))
        w = order[0]
        v = order[1] if len(order) > 1 else -1
        d_prev = dist[self.prev] if self.prev >= 0 else math.inf
        if dist[w] > p.radius:
            # novelty: a new centre, linked to the nearest one
            new = len(self.centres)
            self.centres.append(y.copy())
            self.links[(w, new)] = 1.0
            return self._emit(new, 0.0)
        neighbours = self._linked(w)
        self.centres[w] = self.centres[w] + p.eta_w * (y - self.centres[w])
        for nb in neighbours:
            self.centres[nb] = self.centres[nb] + p.eta_n * (y - self.centres[nb])
        for nb in neighbours:
            key = (min(w, nb), max(w, nb))
            if nb != v:
                self.links[key] *= 1.0 - p.link_decay
                if self.links[key] < p.link_min:
                    del self.links[key]
        if v >= 0:
            self.links[(min(w, v), max(w, v))] = 1.0
        # hysteresis (reconstructed): keep the previous winner unless the new
        # one is closer by the factor 1-h
        if self.prev >= 0 and w != self.prev and dist[w] > (1.0 - p.hysteresis) * d_prev:
            return None
        return self._emit(w, dist[w])

    def nearest(self, y: F64, exclude: int, bound: float) -> list[tuple[int, float]]:
        """``(centre, distance)`` of the centres within ``bound`` of ``y``,
        ``exclude`` left out, nearest first (ties: the lower index)."""
        dist = [(float(np.sqrt(np.sum((c - y) ** 2))), i) for i, c in enumerate(self.centres)]
        return [(i, d) for d, i in sorted(dist) if d <= bound and i != exclude]

    def _emit(self, w: int, d: float) -> tuple[int, float] | None:
        if w == self.prev:
            return None
        self.prev = w
        r = d / self.p.radius
        return w, math.exp(-(r * r))


# ------------------------------------------------------------------------ §3
@dataclass(eq=False)
class _Receptor:
    index: int  # creation order among all receptors (mirrors included)
    id: int  # local id (dense), or the remote id for a mirror
    cls: int
    seq_id: int
    pose: Pose | None
    mod: int = -1  # remote modality index for a mirror, -1 for a local receptor
    alpha: float = 0.0
    s: float = 0.0
    t: float = 0.0
    n: int = 0
    sensors: int = 1
    ins: list[_Edge] = field(default_factory=list)
    outs: list[_Edge] = field(default_factory=list)


@dataclass(eq=False)
class _Edge:
    src: _Receptor
    dst: _Receptor
    delta: float
    sigma: float
    omega: float
    lam: float
    tau: float = 1.0

    def activity(self, p: Params) -> float:
        """α_E = α_src · ω · exp(-(τ·Δt - δ)² / (2σ²))."""
        dt = self.dst.t - self.src.t
        z = self.tau * dt - self.delta
        return self.src.alpha * self.omega * math.exp(-(z * z) / (2.0 * self.sigma * self.sigma))


class _Graph:
    """The temporal event graph with the per-event procedure of §3.1."""

    def __init__(self, p: Params) -> None:
        self.p = p
        self.receptors: list[_Receptor] = []  # all, in creation order
        self.by_class: dict[int, list[_Receptor]] = {}
        self.mirrors: list[dict[int, _Receptor]] = []  # per remote modality index
        self.bundle: list[list[_Receptor]] = []  # most active mirror of the last B lists
        self.n_local = 0
        self.n_edges = 0
        self.n_cross = 0
        self.n = 0  # event counter
        self.act: list[_Receptor] = []
        self.H = 0.0
        self.L: _Receptor | None = None
        self.seq = 0
        self.last_t = -math.inf  # last real or imagined event time
        self.dream: list[_Receptor] = []
        self.imagined_in_row = 0
        self.next_t: float | None = None
        self.next_dst: _Receptor | None = None
        self.next_expect: float | None = None

    # edges ----------------------------------------------------------------
    def create_edge(self, a: _Receptor, b: _Receptor, omega: float | None = None) -> _Edge | None:
        p = self.p
        if a is b or b.mod >= 0:
            return None
        delta = b.t - a.t
        if abs(delta) > p.max_delay:
            return None  # (reconstructed) no edge across a pause
        for e in a.outs:
            if e.dst is b and abs(e.delta - delta) < e.sigma:
                return e
        sigma = max(p.sigma_0 * abs(delta), p.sigma_min)
        e = _Edge(a, b, delta, sigma, p.omega_0 if omega is None else omega, p.lambda_0)
        a.outs.append(e)
        b.ins.append(e)
        if a.mod >= 0:
            self.n_cross += 1
        else:
            self.n_edges += 1
        return e

    def remove_edge(self, e: _Edge) -> None:
        e.src.outs.remove(e)
        e.dst.ins.remove(e)
        if e.src.mod >= 0:
            self.n_cross -= 1
        else:
            self.n_edges -= 1

    # activity ---------------------------------------------------------------
    def _contradicted(self, r: _Receptor) -> bool:
        """Whether a modality sure where it is (a mirror of its bundle at
        ``alpha_high``) has cross edges into ``r`` at half ``omega_0`` or more
        and none brings ``cross_agreement`` of activity (docs/algorithm.md,
        change 7)."""
        p = self.p
        if p.cross_agreement <= 0.0:
            return False
        for mod, remembered in enumerate(self.bundle):
            if not any(m.alpha >= p.alpha_high for m in remembered):
                continue
            # a context r learned: an edge not decayed below half its first weight
            cross = [e for e in r.ins if e.src.mod == mod and e.omega >= 0.5 * p.omega_0]
            if cross and not any(e.activity(p) > p.cross_agreement for e in cross):
                return True
        return False

    def _stimulate(self, r: _Receptor, s: float) -> tuple[float, _Edge | None, int]:
        """Step 2's activity of ``r``: returns (α, E*, X-per-modality count)."""
        p = self.p
        m, e_star = 0.0, None
        xmax = [0.0] * len(self.mirrors)
        for e in r.ins:
            a = e.activity(p)
            if e.src.mod >= 0:
                xmax[e.src.mod] = max(xmax[e.src.mod], a)
            elif a > m:
                m, e_star = a, e
        x = min(p.kappa_x, sum(xmax))
        f = 1.0 - math.exp(-p.c_r * (self.n - r.n))
        alpha = 1.0 - math.exp(-s * f * (1.0 + p.c_a) * (p.eps + m + x))
        sensors = 1 + sum(1 for v in xmax if v > p.alpha_low)
        return alpha, e_star, sensors

    def nearby(
        self, near: list[tuple[int, float]], t: float, radius: float
    ) -> tuple[Hypothesis, ...]:
        """Nearby answers (docs/algorithm.md) for an event that left none.

        Over the nearest clusters that have receptors (at most
        ``nearby_clusters``), each receptor is scored as if its class had fired
        at ``t`` with that cluster's similarity ``exp(-(d/r)²)``: step 2's
        activity from internal input edges, without firing energy or cross
        input, divided by ``nearby_damping``. Reads the graph, changes nothing.
        """
        p = self.p
        scored: list[tuple[float, int, _Receptor]] = []
        asked = 0
        for k, d in near:
            recs = self.by_class.get(k)
            if not recs:
                continue
            if asked == p.nearby_clusters:
                break
            asked += 1
            z = d / radius
            s = math.exp(-(z * z))
            for r in recs:
                m = 0.0
                for e in r.ins:
                    if e.src.mod >= 0 or e.src.alpha <= 0.0:
                        continue
                    dz = e.tau * (t - e.src.t) - e.delta
                    a = e.src.alpha * e.omega * math.exp(-(dz * dz) / (2.0 * e.sigma * e.sigma))
                    m = max(m, a)
                alpha = (1.0 - math.exp(-s * (1.0 + p.c_a) * (p.eps + m))) / p.nearby_damping
                scored.append((-alpha, r.index, r))
        scored.sort(key=lambda x: (x[0], x[1]))
        return tuple(
            Hypothesis(r.id, r.seq_id, -na, r.pose, r.sensors, -na)
            for na, _, r in scored[: p.m_pub]
        )

    def _insert_act(self, r: _Receptor) -> None:
        i = 0
        while i < len(self.act) and self.act[i].alpha >= r.alpha:
            i += 1
        self.act.insert(i, r)
        del self.act[self.p.m_keep :]

    # §3.1 -----------------------------------------------------------------
    def event(self, t: float, k: int, s: float, pose: Pose | None) -> Update:
        p = self.p
        self.n += 1
        old = self.act
        self.act = []
        self.dream = []
        self.imagined_in_row = 0
        decayed: list[_Edge] = []
        for r in self.by_class.get(k, []):
            r.s, r.t = s, t
            alpha, e_star, sensors = self._stimulate(r, s)
            r.alpha, r.sensors = alpha, sensors
            if alpha > p.alpha_high:
                r.n = self.n
            tau_new = 1.0
            if e_star is not None and alpha > p.alpha_low:
                dt = e_star.dst.t - e_star.src.t
                # (reconstructed) only an edge hit within 3σ says how fast we go
                if abs(e_star.tau * dt - e_star.delta) >= 3.0 * e_star.sigma:
                    pass
                elif dt > 0.0:
                    tau_new = e_star.tau + p.c_t * (e_star.delta / dt - e_star.tau)
                else:
                    tau_new = e_star.tau
            for e in r.outs:
                e.tau = tau_new if alpha > p.alpha_low else 1.0
                e.omega -= s * e.lam * p.c_d * e.omega
                decayed.append(e)
            for e in r.ins:
                if e.src.mod >= 0 and e.activity(p) < p.alpha_low:
                    e.omega -= s * e.lam * p.c_xd * e.omega
                    decayed.append(e)
            if alpha > p.alpha_low:
                self._insert_act(r)
        a0 = self.act[0] if self.act else None
        o0 = old[0] if old else None
        # 3. adaptation of the winner's input edges
        if a0 is not None:
            for e in a0.ins:
                a = e.activity(p)
                g = e.lam * s * a
                dt = e.dst.t - e.src.t
                e.sigma += g * (abs(dt - e.delta) + abs(e.delta) * p.p_max - e.sigma)
                e.sigma = max(e.sigma, p.sigma_min)
                e.delta += g * (e.tau * dt - e.delta)
                e.omega += g * (1.0 - e.omega)
                e.lam -= s * a * p.c_lambda * e.lam
        # 4. continuity
        if a0 is not None and o0 is not None and any(e.dst is a0 for e in o0.outs):
            self.H = (1.0 + self.H) / 2.0
        else:
            self.H = self.H / 2.0
            if (
                a0 is not None
                and o0 is not None
                and a0.alpha > p.alpha_high
                and o0.alpha > p.alpha_high
            ):
                self.create_edge(o0, a0, omega=a0.alpha)
        # 5. acquisition; (reconstructed) a pause longer than max_delay ends the run
        created: _Receptor | None = None
        if self.L is not None and t - self.L.t > p.max_delay:
            self.L = None
        if s > p.alpha_high:
            recognised = a0 is not None and a0.alpha >= p.alpha_high and not self._contradicted(a0)
            if recognised:
                assert a0 is not None
                if self.L is not None:
                    self.create_edge(self.L, a0)
                self.L = None
            else:
                if self.L is None:
                    self.seq += 1  # (reconstructed)
                created = self._new_receptor(k, self.seq, pose, s, t)
                if self.L is not None:
                    self.create_edge(self.L, created)
                if o0 is not None and o0.alpha >= p.alpha_high:
                    self.create_edge(o0, created)
                self.L = created
        # 6. cross edges from the remembered mirrors (§5) into the receptor that
        # stands for this event: A0 if recognised, else the new one (reconstructed)
        target = created if created is not None else a0
        if target is not None:
            for remembered in self.bundle:
                for mirror in remembered:
                    self.create_edge(mirror, target)
                remembered.clear()
        # ω < ω_min: removal at the end of the event (reconstructed)
        seen: set[int] = set()
        for e in decayed:
            if id(e) not in seen and e.omega < p.omega_min:
                seen.add(id(e))
                self.remove_edge(e)
        self.last_t = t
        self._schedule()
        hyps = tuple(
            Hypothesis(r.id, r.seq_id, r.alpha, r.pose, r.sensors, r.alpha)
            for r in self.act[: p.m_pub]
        )
        return Update(
            t=t,
            cls=k,
            similarity=s,
            pose=pose,
            hypotheses=hyps,
            continuity=self.H,
            created=None if created is None else created.id,
            receptors=self.n_local,
            edges=self.n_edges,
        )

    def _new_receptor(self, k: int, seq: int, pose: Pose | None, s: float, t: float) -> _Receptor:
        r = _Receptor(index=len(self.receptors), id=self.n_local, cls=k, seq_id=seq, pose=pose)
        r.s, r.t, r.n = s, t, self.n
        self.receptors.append(r)
        self.by_class.setdefault(k, []).append(r)
        self.n_local += 1
        return r

    # §4 -----------------------------------------------------------------------
    def _schedule(self) -> None:
        """The earliest anticipated event after the last one (§4).

        (reconstructed) The expected time is ``t_src + δ/τ``; an event counts
        as missed once it is ``anticipation_margin`` tolerances overdue, so
        the trigger is ``t_src + (δ + margin·σ)/τ``: ordinary timing jitter
        imagines nothing.
        """
        self.next_t, self.next_dst, self.next_expect = None, None, None
        if not self.p.anticipation or self.imagined_in_row >= self.p.max_imagined:
            return
        in_act = {id(r) for r in self.act}
        for src in [*self.act, *self.dream]:
            for e in src.outs:
                if id(e.dst) in in_act:
                    continue
                expect = src.t + e.delta / e.tau
                trigger = src.t + (e.delta + self.p.anticipation_margin * e.sigma) / e.tau
                if expect > self.last_t and (self.next_t is None or trigger < self.next_t):
                    self.next_t, self.next_dst, self.next_expect = trigger, e.dst, expect

    def imagine(self) -> Prediction:
        assert self.next_expect is not None and self.next_dst is not None
        p, ta, r = self.p, self.next_expect, self.next_dst
        r.t = ta
        alpha, _, _ = self._stimulate(r, 1.0)
        r.alpha = alpha / p.d_im
        kept = r.alpha > p.alpha_low
        if kept and all(d is not r for d in self.dream):
            self.dream.append(r)
        self.last_t = ta
        self.imagined_in_row += 1
        self._schedule()
        return Prediction(ta, r.id, r.seq_id, r.cls, r.alpha, kept)

    # §5 -----------------------------------------------------------------------
    def remote(self, mod: int, hyps: Sequence[RemoteHypothesis], t: float) -> None:
        while len(self.mirrors) <= mod:
            self.mirrors.append({})
            self.bundle.append([])
        best: _Receptor | None = None
        for h in hyps:
            mirror = self.mirrors[mod].get(h.id)
            if mirror is None:
                mirror = _Receptor(
                    index=len(self.receptors), id=h.id, cls=-1, seq_id=h.seq_id, pose=None, mod=mod
                )
                self.receptors.append(mirror)
                self.mirrors[mod][h.id] = mirror
            mirror.alpha, mirror.t, mirror.seq_id = h.activity, t, h.seq_id
            if best is None or mirror.alpha > best.alpha:
                best = mirror
        if best is not None:
            self.bundle[mod].append(best)
            del self.bundle[mod][: -self.p.bundle]


# ------------------------------------------------------------------ the API
class ReferenceLearner:
    """Same API as :class:`dtem.core.Learner`, as plain Python objects."""

    def __init__(self, params: Params | None = None, *, modality: str) -> None:
        self.params = params or Params()
        self.modality = modality
        mp = self.params.modality(modality)
        self._pre = Preprocessor(mp.preprocess)
        self._clusterer = ReferenceClusterer(mp.clustering)
        self._graph = _Graph(self.params)
        self._remote_index: dict[str, int] = {}
        self.sample_dim: int | None = None
        self.last_time: float | None = None  # last real sample or event time
        self.samples = 0

    @property
    def next_anticipation(self) -> float | None:
        return self._graph.next_t

    def feed_sample(self, t: float, x: object, pose: Pose | None = None) -> Update | None:
        t = check_time(t, self.last_time)
        arr = check_sample(x, self.sample_dim)
        v = self._pre.transform(arr)
        self.sample_dim = arr.size
        return self._learn_sample(t, v, pose)

    def feed_samples(self, t: object, x: object, pose: object = None) -> list[Update]:
        """As :meth:`dtem.core.Learner.feed_samples`: the batch checked whole, then row by row."""
        ts, xs, poses = check_samples(t, x, pose, self.sample_dim, self.last_time)
        vs = [self._pre.transform(row) for row in xs]
        if ts:
            self.sample_dim = xs.shape[1]
        ups = (self._learn_sample(tf, v, p) for tf, v, p in zip(ts, vs, poses, strict=True))
        return [u for u in ups if u is not None]

    def _learn_sample(self, t: float, v: np.ndarray, pose: Pose | None) -> Update | None:
        self.samples += 1
        self.last_time = t
        y = self._pre.push(v)
        ev = self._clusterer.step(y)
        if ev is None:
            return None
        upd = self._event(t, ev[0], ev[1], pose)
        if not upd.hypotheses and self.params.nearby_clusters > 0:
            radius = self._clusterer.p.radius
            near = self._clusterer.nearest(y, ev[0], self.params.nearby_radii * radius)
            upd = upd._replace(hypotheses=self._graph.nearby(near, t, radius))
        return upd

    def feed_event(self, t: float, cls: int, similarity: float, pose: Pose | None = None) -> Update:
        t, cls, similarity, pose = check_event(t, cls, similarity, pose, self.last_time)
        self.last_time = t
        return self._event(t, cls, similarity, pose)

    def feed_events(
        self, t: object, cls: object, similarity: object, pose: object = None
    ) -> list[Update]:
        ts = np.asarray(t, dtype=np.float64)
        ks = np.asarray(cls)
        ss = np.asarray(similarity, dtype=np.float64)
        poses = None if pose is None else np.asarray(pose, dtype=np.float64)
        out = []
        for i in range(ts.size):
            ps = (
                None
                if poses is None
                else (float(poses[i, 0]), float(poses[i, 1]), float(poses[i, 2]))
            )
            out.append(self.feed_event(float(ts[i]), int(ks[i]), float(ss[i]), ps))
        return out

    def _event(self, t: float, cls: int, s: float, pose: Pose | None) -> Update:
        imagined = []
        g = self._graph
        while g.next_t is not None and g.next_t < t:
            imagined.append(g.imagine())
        upd = g.event(t, cls, s, pose)
        return upd._replace(imagined=tuple(imagined))

    def feed_remote(
        self,
        modality: str,
        hypotheses: Sequence[RemoteHypothesis | Hypothesis],
        t: float | None = None,
    ) -> None:
        hyps, t_list = check_remote(modality, self.modality, hypotheses, t, self.last_time)
        mod = self._remote_index.get(modality)
        if mod is None:
            if len(self._remote_index) >= self.params.max_modalities:
                raise InvalidRemoteError(
                    f"too many remote modalities (max {self.params.max_modalities})"
                )
            mod = self._remote_index[modality] = len(self._remote_index)
        self._graph.remote(mod, hyps, t_list)

    def anticipate(self, now: float) -> Prediction | None:
        g = self._graph
        if g.next_t is None or not g.next_t < now:
            return None
        return g.imagine()

    def seq_of(self, receptor: int) -> int:
        """The sequence id of local receptor ``receptor``."""
        local = [r for r in self._graph.receptors if r.mod < 0]
        if not 0 <= receptor < len(local):
            raise InvalidRemoteError(f"no local receptor {receptor}")
        return local[receptor].seq_id

    def place_receptors(self, receptor: int, within: float) -> list[int]:
        """Only ``receptor``: the reference keeps no creation times (no keyframes)."""
        return [receptor]

    def cross_inputs(self, receptor: int) -> list[tuple[str, int, float]]:
        """Cross edges into local receptor ``receptor``: (modality, remote id, ω)."""
        mods = sorted(self._remote_index, key=self._remote_index.__getitem__)
        local = [r for r in self._graph.receptors if r.mod < 0]
        if not 0 <= receptor < len(local):
            raise InvalidRemoteError(f"no local receptor {receptor}")
        out = [(mods[e.src.mod], e.src.id, e.omega) for e in local[receptor].ins if e.src.mod >= 0]
        return sorted(out, key=lambda c: -c[2])

    def stats(self) -> dict[str, int]:
        g = self._graph
        return {
            "receptors": g.n_local,
            "mirrors": len(g.receptors) - g.n_local,
            "edges": g.n_edges,
            "cross_edges": g.n_cross,
            "clusters": len(self._clusterer.centres),
            "events": g.n,
            "samples": self.samples,
        }

    def to_graphml(self) -> str:
        """The map as GraphML, as :meth:`dtem.core.Learner.to_graphml` writes it."""
        from .export import graphml_of

        return graphml_of(self.to_json())

    def to_json(self) -> dict[str, Any]:
        """The map in the format of :func:`dtem.core.export.map_json`."""
        g = self._graph
        mods = sorted(self._remote_index, key=self._remote_index.__getitem__)

        def key(r: _Receptor) -> str:
            return f"r{r.id}" if r.mod < 0 else f"m:{mods[r.mod]}:{r.id}"

        def edge(e: _Edge) -> dict[str, object]:
            return {
                "src": key(e.src),
                "dst": key(e.dst),
                "delta": e.delta,
                "sigma": e.sigma,
                "omega": e.omega,
                "lambda": e.lam,
                "tau": e.tau,
            }

        local = [r for r in g.receptors if r.mod < 0]
        return {
            "modality": self.modality,
            "stats": self.stats(),
            "receptors": [
                {
                    "id": r.id,
                    "cls": r.cls,
                    "seq_id": r.seq_id,
                    "activity": r.alpha,
                    "t": r.t,
                    "pose": None if r.pose is None else list(r.pose),
                }
                for r in local
            ],
            "mirrors": [
                {"modality": mods[r.mod], "id": r.id, "activity": r.alpha, "t": r.t}
                for r in g.receptors
                if r.mod >= 0
            ],
            "edges": [edge(e) for r in local for e in r.outs],
            "cross_edges": [edge(e) for r in g.receptors if r.mod >= 0 for e in r.outs],
        }

    def to_bytes(self) -> bytes:
        """The whole state as plain msgpack (see :mod:`.reference_snapshot`)."""
        from .reference_snapshot import encode

        return encode(self)

    @classmethod
    def from_bytes(cls, data: bytes) -> ReferenceLearner:
        """Restore from :meth:`to_bytes`; every field is checked, nothing is
        unpickled (the bytes may come from the network)."""
        from .reference_snapshot import decode

        return decode(data)
