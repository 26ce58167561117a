"""The event kernel's shortcuts give the floats the full computation gives.

Step 2 skips the ``exp`` of an internal input edge past ``P_QSKIP`` (its
activity could not change ``eps + m``), and does not walk the inputs of a
receptor past its ``RF_LATE`` (none of them could count). The oracle tests
check the whole learner against the reference within 1e-9; these check the
bounds themselves, and that the shortcuts change no bit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dtem.core import Learner, Params
from dtem.core import graph as g
from dtem.core.types import RemoteHypothesis
from streams import random_walk_events


@pytest.mark.parametrize("eps", [1e-300, 1e-12, 1e-3, 0.01, 0.0137, 0.5, 1.0, 7.3])
def test_a_skipped_input_could_not_change_eps_plus_m(eps: float) -> None:
    q0 = g.idle_input_skip(eps)
    for q in np.nextafter(q0, math.inf) + np.array([0.0, 1e-9, 0.5, 3.0]):
        # source activity and weight are at most 1: exp(-q) bounds the edge
        assert eps + math.exp(-float(q)) == eps


def test_the_skip_is_a_real_shortcut_at_the_default_eps() -> None:
    q = g.GraphStore(Params()).pf[g.P_QSKIP]
    assert q == g.idle_input_skip(Params().eps)
    assert 40.0 < q < 50.0  # against 746 where exp underflows to 0.0


def test_no_eps_leaves_only_the_exact_underflow() -> None:
    assert g.idle_input_skip(0.0) == g._EXP_ZERO
    assert math.exp(-g._EXP_ZERO) == 0.0


def test_prefetch_hints_compile_and_change_nothing() -> None:
    import numba

    from dtem.core._prefetch import prefetch, prefetch2

    @numba.njit
    def hint_all(a: np.ndarray, b: np.ndarray) -> float:
        for i in range(a.shape[0]):
            prefetch(a, i)
        for j in range(b.shape[1]):
            prefetch2(b, 0, j)
        return a.sum() + b.sum()

    a, b = np.arange(10.0), np.asfortranarray(np.arange(24.0).reshape(3, 8))
    before = a.copy(), b.copy()
    assert hint_all(a, b) == before[0].sum() + before[1].sum()
    assert np.array_equal(a, before[0]) and np.array_equal(b, before[1])

    @numba.njit
    def wrong(a: np.ndarray) -> None:
        prefetch2(a, 0, 0)  # a 1-D array: refused when compiled

    with pytest.raises(numba.core.errors.TypingError):
        wrong(a)


def _fed(t0: float, params: Params, walk_all: bool, n: int = 3000) -> tuple[Learner, list]:
    """A learner fed a random walk starting at clock ``t0``, with remote input
    from a second modality every few events; ``walk_all`` turns the ``RF_LATE``
    shortcut off (an infinite factor: every receptor with an input is walked)."""
    lrn = Learner(params, modality="a")
    if walk_all:
        lrn._g.pf[g.P_LATE] = math.inf
    ups = []
    for i, (t, k, s, pose) in enumerate(random_walk_events(n, places=80, seed=5)):
        ups.append(lrn.feed_event(t0 + t, k, s, pose))
        if i % 7 == 0:
            lrn.feed_remote("b", [RemoteHypothesis(i % 13, 0, 0.9)], t=t0 + t)
    return lrn, ups


@pytest.mark.parametrize("t0", [0.0, 1.7e9])  # a log's own clock, and Unix time
@pytest.mark.parametrize("sigma_min", [0.05, 1e-4])
def test_skipping_receptors_past_their_late_time_changes_no_bit(
    t0: float, sigma_min: float
) -> None:
    params = Params(sigma_min=sigma_min)
    fast, fast_ups = _fed(t0, params, walk_all=False)
    slow, slow_ups = _fed(t0, params, walk_all=True)
    assert fast_ups == slow_ups  # every field of every Update, floats exactly
    assert fast.to_bytes() == slow.to_bytes()
    assert fast.stats()["cross_edges"] > 0 and any(u.imagined for u in fast_ups)


def _late_bounds(lrn: Learner) -> tuple[np.ndarray, np.ndarray]:
    """Each local receptor's ``RF_LATE``, and the latest time any of its
    internal inputs counts, from the edges (``_late``; infinite for a receptor
    with a cross input)."""
    st = lrn._g
    n, hwm = st.n_receptors, int(st.gs[g.G_HWM])
    src, dst = st.ei[g.EI_SRC, :hwm], st.ei[g.EI_DST, :hwm]
    live = np.flatnonzero(src >= 0)
    src, dst = src[live], dst[live]
    delta, sigma, tau = (st.ef[f, live] for f in (g.EF_DELTA, g.EF_SIGMA, g.EF_TAU))
    t_src = st.rf[g.RF_T, src]
    q = st.pf[g.P_QSKIP]
    need = np.where(
        st.ri[g.RI_MOD, src] >= 0, math.inf, t_src + (delta + math.sqrt(2 * q) * sigma) / tau
    )
    latest = np.full(n, -math.inf)
    np.maximum.at(latest, dst, need)
    local = st.ri[g.RI_MOD, :n] < 0
    return st.rf[g.RF_LATE, :n][local], latest[local]


def test_late_times_bound_every_input_and_leave_most_receptors_past_them() -> None:
    # the fusion veto off (change 7): the stream's remote lists are random
    # ids, sure at 0.9, whose "not here" makes receptors (535 instead of 484)
    # that carry cross inputs, which the shortcut never skips (0.44 of them
    # past their late time instead of 0.62)
    lrn, ups = _fed(0.0, Params(cross_agreement=0.0), walk_all=False, n=4000)
    for state in (lrn, Learner.from_bytes(lrn.to_bytes())):  # kept, and rebuilt
        late, latest = _late_bounds(state)
        assert (late >= latest).all()
        assert np.mean(late < ups[-1].t) > 0.5  # the shortcut is taken


@pytest.mark.slow
def test_a_map_growing_past_touch_from_stops_keeping_late_times_and_changes_no_bit() -> None:
    ev = list(random_walk_events(36_000, places=30_000, per_class=10, seed=6))
    t, k, s, pose = (np.array(c) for c in zip(*ev, strict=True))
    learners = []
    for walk_all in (False, True):
        lrn = Learner(modality="a")
        if walk_all:
            lrn._g.pf[g.P_LATE] = math.inf
        half = len(ev) // 2  # a restore on the way (RF_LATE rebuilt)
        ups = lrn.feed_events(t[:half], k[:half], s[:half], pose[:half])
        lrn = Learner.from_bytes(lrn.to_bytes())
        if walk_all:
            lrn._g.pf[g.P_LATE] = math.inf
            lrn._g.rebuild_late()
        ups += lrn.feed_events(t[half:], k[half:], s[half:], pose[half:])
        learners.append((lrn, ups))
    (fast, fast_ups), (slow, slow_ups) = learners
    assert fast.stats()["receptors"] > g.TOUCH_FROM  # both regimes ran
    assert fast_ups == slow_ups and fast.to_bytes() == slow.to_bytes()
