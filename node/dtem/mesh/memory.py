"""Memory of a long-running process: big buffers go back to the system when freed."""

from __future__ import annotations

import ctypes
import ctypes.util

__all__ = ["return_big_buffers"]

M_MMAP_THRESHOLD = -3
"""glibc's ``mallopt`` parameter (malloc.h)."""


def return_big_buffers(threshold: int = 1 << 20) -> bool:
    """Have glibc's malloc serve every block of ``threshold`` bytes or more with
    a mapping of its own, which freeing gives back to the system at once.

    Why: a node and a store hold snapshots of tens of MB, several copies of
    one while it is encoded and put. After the first such block is freed,
    glibc raises its threshold (up to 32 MB) and serves the next ones from the
    thread's heap, which keeps the pages: each snapshot then left a node's RSS
    higher, and RSS grew with the map at several times its size
    (docs/reliability.md, "The soak"). Setting the threshold stops that
    adjustment. The learner allocates no block this big per sample, so its
    speed is unchanged. Returns False where there is no glibc (nothing changes).
    """
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, threshold))
