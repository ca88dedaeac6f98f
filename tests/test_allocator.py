"""glibc keeps the learner's large frame batches in the heap (lgpmarl.allocator)."""

import ctypes.util
import sys

import pytest

from lgpmarl.allocator import keep_large_blocks, release_free_heap


@pytest.mark.skipif(not sys.platform.startswith("linux") or "libc" not in (ctypes.util.find_library("c") or ""),
                    reason="glibc only")
def test_glibc_accepts_the_thresholds():
    """mallopt refuses values out of its range (returns 0): both thresholds must be accepted."""
    assert keep_large_blocks()


@pytest.mark.skipif(not sys.platform.startswith("linux") or "libc" not in (ctypes.util.find_library("c") or ""),
                    reason="glibc only")
def test_freed_heap_goes_back_to_the_kernel_when_released():
    """Blocks under the mmap threshold stay resident once freed (below the trim threshold) until released."""
    import psutil
    import torch

    keep_large_blocks()
    rss = lambda: psutil.Process().memory_info().rss  # noqa: E731
    blocks = [torch.ones(1 << 18) for _ in range(200)]  # 200 x 1 MB, from the heap
    before = rss()
    del blocks
    kept = rss()
    assert release_free_heap()
    assert before - kept < 50e6 and kept - rss() > 150e6
