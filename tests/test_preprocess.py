"""Preprocessing: the quantile kernel gives numpy's floats, sectors and smoothing."""

from __future__ import annotations

import numpy as np
import pytest

from dtem.core import InvalidSampleError, PreprocessParams
from dtem.core.preprocess import Preprocessor


@pytest.mark.parametrize("bins", [1, 2, 7, 12, 18, 36])
@pytest.mark.parametrize("n", [1, 2, 5, 90, 361])
def test_quantiles_are_numpys(bins: int, n: int) -> None:
    rng = np.random.default_rng(bins * 1000 + n)
    pre = Preprocessor(PreprocessParams(kind="quantiles", bins=bins, max_range=10.0))
    for _ in range(50):
        x = rng.uniform(-1.0, 30.0, n)
        x[rng.random(n) < 0.2] = 10.0  # ties and values at the clip
        want = np.quantile(np.clip(x, 0.0, 10.0), np.linspace(0.0, 1.0, bins)) / 10.0
        assert np.array_equal(pre.transform(x), want)


def test_sectors_and_scale() -> None:
    x = np.arange(12, dtype=np.float64)
    sec = Preprocessor(PreprocessParams(kind="sectors", bins=3, max_range=8.0))
    assert sec.transform(x) == pytest.approx([1.5 / 8, 5.5 / 8, 8.0 / 8])
    with pytest.raises(InvalidSampleError, match="fewer than"):
        sec.transform(np.ones(2))
    plain = Preprocessor(PreprocessParams(kind="none", scale=2.0))
    assert plain.transform(x) == pytest.approx(x / 2.0)


def test_smoothing_window_means_the_last_vectors() -> None:
    pre = Preprocessor(PreprocessParams(smooth=3))
    out = [pre.push(np.array([float(v)])) for v in (3.0, 6.0, 9.0, 12.0)]
    assert [o[0] for o in out] == [3.0, 4.5, 6.0, 9.0]


def test_smoothing_equals_numpys_mean() -> None:
    rng = np.random.default_rng(1)
    pre = Preprocessor(PreprocessParams(smooth=5))
    seen: list[np.ndarray] = []
    for _ in range(200):
        v = rng.uniform(0.0, 1.0, 18)
        seen = [*seen[-4:], v]
        assert np.array_equal(pre.push(v), np.mean(seen, axis=0))
