"""Verification spread over the machine's cores.

The matcher's kernels release the GIL (``nogil``), so candidates verified in
threads run side by side. Each result depends on its own candidate only and
comes back in the order given, so how the work is split never changes an
answer: the learner stays a pure function of its input.

``DTEM_VERIFY_THREADS`` sets how many threads verify (default: the cores this
process may run on, at most 4; 1 verifies in the calling thread only), for a
machine whose cores other nodes already use.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

__all__ = ["each", "threads"]

T = TypeVar("T")
R = TypeVar("R")

_MAX_THREADS = 4
_SMALLEST_SHARE = 2  # items a thread gets at least: fewer are not worth a hand-off
_pool: ThreadPoolExecutor | None = None
_pool_size = 0


def threads() -> int:
    """How many threads verify (see the module docstring)."""
    text = os.environ.get("DTEM_VERIFY_THREADS")
    if text is not None:
        try:
            return max(1, int(text))
        except ValueError:
            raise ValueError(f"DTEM_VERIFY_THREADS must be a whole number, not {text!r}") from None
    affinity = getattr(os, "sched_getaffinity", None)  # not on macOS or Windows
    cores = len(affinity(0)) if affinity is not None else (os.cpu_count() or 1)
    return max(1, min(_MAX_THREADS, cores))


def each(fn: Callable[[T], R], items: Sequence[T]) -> list[R]:
    """``[fn(x) for x in items]``, the items split into contiguous shares, one
    per thread; the caller's thread works the first share itself."""
    n = min(threads(), len(items) // _SMALLEST_SHARE)
    if n < 2:
        return [fn(x) for x in items]
    pool = _pool_of(n - 1)
    bounds = [len(items) * k // n for k in range(n + 1)]
    shares = [items[bounds[k] : bounds[k + 1]] for k in range(n)]
    futures = [pool.submit(_work, fn, s) for s in shares[1:]]
    out = _work(fn, shares[0])
    for f in futures:
        out.extend(f.result())
    return out


def _work(fn: Callable[[T], R], share: Sequence[T]) -> list[R]:
    return [fn(x) for x in share]


def _pool_of(size: int) -> ThreadPoolExecutor:
    """The shared pool, made (again, larger) when it has fewer than ``size`` threads."""
    global _pool, _pool_size
    if _pool is None or _pool_size < size:
        if _pool is not None:
            _pool.shutdown(wait=False)
        _pool, _pool_size = ThreadPoolExecutor(size, thread_name_prefix="dtem-verify"), size
    return _pool
