"""The event kernel's shortcuts give the floats the full computation gives.

Step 2 skips the ``exp`` of an internal input edge past ``P_QSKIP`` (its
activity could not change ``eps + m``); the oracle tests check the whole
learner against the reference, these the bound itself.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dtem.core import Params
from dtem.core import graph as g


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
