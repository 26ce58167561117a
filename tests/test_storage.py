"""The graph's storage: cache-line records seen through two typed views."""

from __future__ import annotations

import numpy as np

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
    assert st.rf.strides[1] == 128 and st.ef.strides[1] == 64
    assert st.rf.flags.f_contiguous and st.ri.flags.f_contiguous
    assert st.ef.flags.f_contiguous and st.ei.flags.f_contiguous
    # what an event reads of a receptor is on its first line
    first_line = {g.RF_ALPHA, g.RF_T, g.RF_S, g.RI_N, g.RI_FIRST_IN, g.RI_FIRST_OUT, g.RI_MOD}
    assert max(first_line) < 8


def test_growth_keeps_every_field_bit_for_bit() -> None:
    st = _grown_learner()._g
    n, hwm = st.n_receptors, int(st.gs[g.G_HWM])
    before = [a.copy() for a in (*st.receptor_fields(n), *st.edge_fields(hwm))]
    st.ensure(receptors=5 * st.rf.shape[1], edges=3 * st.ef.shape[1])
    after = (*st.receptor_fields(n), *st.edge_fields(hwm))
    for a, b in zip(before, after, strict=True):
        assert a.tobytes() == b.tobytes()
    assert st.rf.ctypes.data % 64 == 0 and st.ef.ctypes.data % 64 == 0
    # the new slots are blank: floats 0, links -1
    rf, ri = st.receptor_fields(st.rf.shape[1])
    assert not rf[:, n:].any() and (ri[:, n:] == -1).all()
    ef, ei = st.edge_fields(st.ef.shape[1])
    assert not ef[:, hwm:].any() and (ei[:, hwm:] == -1).all()


def test_clearing_a_receptor_leaves_its_neighbours() -> None:
    st = _grown_learner()._g
    rf, ri = (a.copy() for a in st.receptor_fields(st.n_receptors))
    st.clear_receptor(5)
    rf2, ri2 = st.receptor_fields(st.n_receptors)
    assert not rf2[:, 5].any() and (ri2[:, 5] == -1).all()
    keep = np.arange(rf.shape[1]) != 5
    assert (rf2[:, keep] == rf[:, keep]).all() and (ri2[:, keep] == ri[:, keep]).all()
