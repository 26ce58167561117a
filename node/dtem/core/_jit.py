"""Numba options in one place: every kernel is compiled with these.

``cache=True`` so a restarted node starts warm; no ``fastmath``, because the
kernels must give the reference learner's floating-point results.

Three decorators, by what a function does with arrays:

- :func:`kernel` may allocate (numba's reference counting on);
- :func:`borrowing_kernel` only reads and writes the arrays it is given. It is
  compiled without reference counting, which otherwise costs two atomic
  operations per array argument on every call (the hottest code of an event
  in perf: docs/performance.md); numba refuses to compile an allocation in
  it, so the promise is checked;
- :func:`inlined` helpers are pasted into each caller in numba's IR: no call,
  no copying of array structs onto the stack. For the small functions an
  event runs once per receptor; inlining more costs compile time for little.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])

JIT_OPTIONS: dict[str, Any] = {
    "cache": True,
    "nogil": True,
    "fastmath": False,
    "error_model": "numpy",
}
# ``_nrt`` switches numba's reference counting off: an underscored option, but
# numba compiles parts of itself with it (numba/misc/mergesort.py)
_BORROWING: dict[str, Any] = {**JIT_OPTIONS, "_nrt": False}
_INLINED: dict[str, Any] = {**_BORROWING, "inline": "always"}


def drop_stale_cache(package: Path) -> None:
    """Delete numba's cache of ``package`` when any of its sources changed.

    Numba keys a cached kernel on its own file's timestamp only: a kernel
    that inlines or calls helpers of *another* module of the package would
    load stale machine code after an edit of that module, silently. So the
    package's ``__pycache__`` keeps a digest of all its sources, and a new
    digest drops every ``.nbi``/``.nbc`` there before any kernel is called.
    """
    digest = hashlib.sha256()
    for src in sorted(package.glob("*.py")):
        digest.update(src.name.encode() + b"\0" + src.read_bytes())
    cache = package / "__pycache__"
    stamp = cache / "numba-sources.sha256"
    want = digest.hexdigest()
    try:
        if stamp.read_text() == want:
            return
    except OSError:
        pass
    try:
        cache.mkdir(exist_ok=True)
        for f in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
            f.unlink(missing_ok=True)
        stamp.write_text(want)
    except OSError:  # a read-only install: numba then caches elsewhere or not at all
        pass


def kernel(fn: F) -> F:
    """Compile ``fn`` with the project's numba options."""
    return numba.njit(**JIT_OPTIONS)(fn)  # type: ignore[no-any-return]


def borrowing_kernel(fn: F) -> F:
    """Compile ``fn``, which allocates no array, without reference counting."""
    return numba.njit(**_BORROWING)(fn)  # type: ignore[no-any-return]


def inlined(fn: F) -> F:
    """Compile ``fn`` to be inlined into its callers (no allocation either)."""
    return numba.njit(**_INLINED)(fn)  # type: ignore[no-any-return]
