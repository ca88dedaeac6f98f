"""glibc keeps the learner's large frame batches in the heap (lgpmarl.allocator)."""

import ctypes.util
import sys

import pytest

from lgpmarl.allocator import keep_large_blocks


@pytest.mark.skipif(not sys.platform.startswith("linux") or "libc" not in (ctypes.util.find_library("c") or ""),
                    reason="glibc only")
def test_glibc_accepts_the_thresholds():
    """mallopt refuses values out of its range (returns 0): both thresholds must be accepted."""
    assert keep_large_blocks()
