"""Freed memory goes back to the system on glibc (the long-stream RSS fix), a no-op elsewhere."""

from __future__ import annotations

import platform

import numpy as np
import pytest

from gcut3r.inference import heap


def _rss_mb() -> float:
    import resource

    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


@pytest.mark.skipif(platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc only")
def test_freed_heap_pages_go_back_to_the_system():
    # 2,000 buffers of 100 kB (below glibc's mmap threshold: they live in the heap), every other one
    # freed: the heap keeps ~100 MB of holes, which the call returns
    keep = [np.ones(12_500) for _ in range(2_000)]
    del keep[::2]
    before = _rss_mb()
    assert heap.release_free_heap()
    after = _rss_mb()
    del keep
    assert before - after > 50, (before, after)


def test_no_op_without_malloc_trim(monkeypatch):
    monkeypatch.setattr(heap, "_malloc_trim", lambda: None)
    assert heap.release_free_heap() is False
