"""The graph's layout: record fields on their line, parameters by name."""

from __future__ import annotations

import numpy as np
import pytest

from dtem.core import Params
from dtem.core import graph as g
from dtem.core.graph import layout, parameters


def _values(prefix: str) -> list[int]:
    return [v for n, v in vars(layout).items() if n.startswith(prefix) and isinstance(v, int)]


@pytest.mark.parametrize(
    ("prefix", "slots"),
    [
        ("RF_", range(0, 4)),  # float64 words of a receptor's line
        ("RI_", range(8, 16)),  # its int32 slots after them
        ("RL_", range(2)),
        ("EF_", range(0, layout.NEF)),
        ("EI_", range(10, 16)),  # the int32 slots after an edge's 5 floats
        ("G_", range(layout.G_FIXED + 1)),  # G_FIXED: where the lists start
        ("GF_", range(layout.NGF)),
        ("CT_", range(4)),
        ("P_", range(layout.NPF)),
        ("PI_", range(layout.NPI)),
        ("OI_", range(layout.OI_FIXED + 1)),
        ("H_", range(layout.NH)),
    ],
)
def test_each_field_has_its_own_slot_inside_the_record(prefix: str, slots: range) -> None:
    vals = _values(prefix)
    if prefix == "EI_":
        vals.remove(layout.EI_FIRST)  # an alias of EI_SRC
    if prefix == "CT_":
        vals.remove(layout.CT_FIRST_CAP)  # a capacity, not a row
    assert len(set(vals)) == len(vals)
    assert set(vals) <= set(slots)


def test_parameter_vectors_hold_each_named_field() -> None:
    p = Params(eps=0.02, c_a=0.3, m_keep=40, bundle=3, anticipation=False)
    st = g.GraphStore(p)
    assert st.pf[g.P_EPS] == 0.02 and st.pf[g.P_CA] == 0.3
    assert st.pf[g.P_MAXDELAY] == p.max_delay and st.pf[g.P_DIM] == p.d_im
    assert st.pf[g.P_QSKIP] == g.idle_input_skip(0.02)
    assert st.pi[g.PI_M] == 40 and st.pi[g.PI_B] == 3 and st.pi[g.PI_ANTIC] == 0
    assert st.pi[g.PI_OFF_DREAM] == g.G_FIXED + 40  # ACT's 40 entries come first
    assert st.pf.size == g.NPF and st.pi.size == g.NPI


def test_a_vector_whose_fields_miss_or_share_an_index_is_refused() -> None:
    with pytest.raises(ValueError, match="do not fill"):
        parameters.named_vector({0: 1.0, 2: 2.0}, 3, np.float64)
    with pytest.raises(ValueError, match="do not fill"):
        parameters.named_vector({0: 1.0, 1: 2.0}, 3, np.float64)  # two names on index 1: one lost
