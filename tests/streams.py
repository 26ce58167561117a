"""Seeded synthetic input streams shared by the core tests and benchmarks."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np


def random_walk_events(
    n: int, places: int = 60, per_class: int = 4, seed: int = 0
) -> Iterator[tuple[float, int, float, tuple[float, float, float]]]:
    """Events of a robot wandering over ``places`` places, ``per_class`` places
    per event class, mostly forward with random jumps, jittered timing."""
    rng = np.random.default_rng(seed)
    cls_of = rng.integers(0, max(1, places // per_class), places)
    place, t = 0, 0.0
    for _ in range(n):
        step = 1 if rng.random() < 0.9 else int(rng.integers(-3, 4))
        place = (place + step) % places
        t += max(0.05, 1.0 + 0.1 * rng.standard_normal())
        yield t, int(cls_of[place]), float(rng.uniform(0.55, 1.0)), (float(place), 0.0, 0.0)


def random_walk_samples(
    n: int, places: int = 30, dim: int = 6, noise: float = 0.02, seed: int = 0
) -> Iterator[tuple[float, np.ndarray, tuple[float, float, float]]]:
    """Noisy samples around one centre per place, the place advancing at random."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0.0, 1.0, (places, dim))
    place, t = 0, 0.0
    for _ in range(n):
        if rng.random() < 0.3:
            place = (place + 1) % places
        t += 0.25
        yield t, centres[place] + noise * rng.standard_normal(dim), (float(place), 0.0, 0.0)
