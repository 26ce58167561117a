"""The graph's storage: cache-line records seen through two typed views."""

from __future__ import annotations

import numpy as np
import pytest

from dtem.core import Learner
from dtem.core import graph as g
from streams import random_walk_events


def _grown_learner(n: int = 3000) -> Learner:
    lrn = Learner(modality="storage")
    t, k, s, p = map(np.array, zip(*random_walk_events(n, places=400, per_class=5), strict=True))
    lrn.feed_events(t, k.astype(np.int64), s, p)
    return lrn


def test_records_start_on_cache_lines_and_fill_them() -> None:
    st = _grown_learner()._g
    assert st.rf.ctypes.data % 64 == 0 and st.ef.ctypes.data % 64 == 0
    assert st.rf.ctypes.data == st.ri.ctypes.data and st.ef.ctypes.data == st.ei.ctypes.data
    assert st.rf.strides[1] == 64 and st.ef.strides[1] == 64
    assert st.rf.flags.f_contiguous and st.ri.flags.f_contiguous
    assert st.ef.flags.f_contiguous and st.ei.flags.f_contiguous
    # the int32 slots of the record's one line follow its float words
    floats = (g.RF_ALPHA, g.RF_T, g.RF_LATE, g.RF_N)
    ints = (g.RI_FIRST_IN, g.RI_FIRST_OUT, g.RI_MOD, g.RI_SENSORS, g.RI_CLS, g.RI_ID, g.RI_SEQ)
    assert 2 * (max(floats) + 1) <= min(ints) and max(*ints, g.RI_HASPOSE) < 2 * g.REC_WORDS


def test_growth_keeps_every_field_bit_for_bit() -> None:
    st = _grown_learner()._g
    n, hwm = st.n_receptors, int(st.gs[g.G_HWM])
    before = [a.copy() for a in (*st.receptor_fields(n), *st.edge_fields(hwm))]
    st.ensure(receptors=5 * st.rf.shape[1], edges=3 * st.ef.shape[1])
    after = (*st.receptor_fields(n), *st.edge_fields(hwm))
    for a, b in zip(before, after, strict=True):
        assert a.tobytes() == b.tobytes()
    assert st.rf.ctypes.data % 64 == 0 and st.ef.ctypes.data % 64 == 0
    # the new slots are blank: floats (the event count among them) 0, ints -1
    rf, ri = st.receptor_fields(st.rf.shape[1])
    floats = [j for j, (view, _) in enumerate(g.SNAPSHOT_RI) if view == "rf"]
    assert not rf[:, n:].any() and not ri[floats, n:].any()
    assert (np.delete(ri, floats, axis=0)[:, n:] == -1).all()
    ef, ei = st.edge_fields(st.ef.shape[1])
    assert not ef[:, hwm:].any() and (ei[:, hwm:] == -1).all()


def test_clearing_a_receptor_leaves_its_neighbours() -> None:
    st = _grown_learner()._g
    rf, ri = (a.copy() for a in st.receptor_fields(st.n_receptors))
    st.clear_receptor(5)
    rf2, ri2 = st.receptor_fields(st.n_receptors)
    assert not rf2[:, 5].any() and st.rf[g.RF_N, 5] == 0.0
    assert (st.ri[g.RI_FIRST_IN : g.RI_HASPOSE + 1, 5] == -1).all() and (st.rl[:, 5] == -1).all()
    keep = np.arange(rf.shape[1]) != 5
    assert (rf2[:, keep] == rf[:, keep]).all() and (ri2[:, keep] == ri[:, keep]).all()


def test_growth_beyond_int32_indices_is_refused_and_changes_nothing() -> None:
    st = _grown_learner(200)._g
    before = [a.copy() for a in st.arrays()]
    with pytest.raises(OverflowError, match="at most"):
        st.ensure(receptors=g.MAX_RECORDS)
    with pytest.raises(OverflowError, match="at most"):
        st.ensure(edges=g.MAX_RECORDS)
    for a, b in zip(before, st.arrays(), strict=True):
        assert a.tobytes() == b.tobytes()
