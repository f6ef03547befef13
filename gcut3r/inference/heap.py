"""Giving freed memory back to the system while a long stream runs.

Each streamed frame allocates and frees numpy and torch buffers whose sizes vary (the filtered
points of a frame, say). glibc's allocator keeps much of what is freed in its heaps instead of
returning it, so a process's resident memory creeps up over thousands of frames although what is
in use stays flat (measured with ``benchmarks/bench_memory.py --malloc-trim``: 56 MB of growth
over 2,000 tiny-model frames without, 3 MB with). :func:`release_free_heap` asks glibc to return
those pages (``malloc_trim(0)``); on other C libraries it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools


@functools.cache
def _malloc_trim():
    """glibc's ``malloc_trim``, or None where the C library has none (musl, macOS, Windows)."""
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        return ctypes.CDLL(name).malloc_trim
    except (OSError, AttributeError):
        return None


def release_free_heap() -> bool:
    """Return freed heap pages to the system; True where the C library could be asked."""
    trim = _malloc_trim()
    if trim is None:
        return False
    trim(0)
    return True
