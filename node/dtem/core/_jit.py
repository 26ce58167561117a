"""Numba options in one place: every kernel is compiled with these.

``cache=True`` so a restarted node starts warm; no ``fastmath``, because the
kernels must give the reference learner's floating-point results.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])

JIT_OPTIONS: dict[str, Any] = {
    "cache": True,
    "nogil": True,
    "fastmath": False,
    "error_model": "numpy",
}


def kernel(fn: F) -> F:
    """Compile ``fn`` with the project's numba options."""
    return numba.njit(**JIT_OPTIONS)(fn)  # type: ignore[no-any-return]
