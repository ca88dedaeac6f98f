"""Large tensors from the heap instead of fresh pages (glibc only; a no-op elsewhere).

glibc serves a block above its mmap threshold (128 kB at first) with fresh pages from the
kernel and returns them when the block is freed. A learner update allocates and frees the same
few 13 MB frame batches (64 x 6 x 115 x 75 float32) many times, so every one of them is
page-faulted in again: on the project's 2-core machine that made a gradient step 1.5x slower
(70-75 ms against 48 ms) and an env step at B = 64 1.3x slower (`make bench` measures both).
Raising the threshold to glibc's maximum (32 MB) and the trim threshold above it keeps such
blocks in the heap for reuse. Resident memory grows by at most what the largest working set
already needed.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # mallopt parameters, <malloc.h>
MMAP_THRESHOLD = 32 << 20  # bytes: glibc's upper limit on 64-bit systems
TRIM_THRESHOLD = 256 << 20  # bytes of free heap top kept before it is returned to the kernel


def _glibc(name: str):
    """The C library's function ``name``, or None off Linux and glibc (musl has no mallopt)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None
    return getattr(libc, name, None)


def keep_large_blocks() -> bool:
    """Set glibc's mmap and trim thresholds; True when both took effect."""
    mallopt = _glibc("mallopt")
    if mallopt is None:
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))


def release_free_heap() -> bool:
    """Give the heap's free pages back to the kernel (``malloc_trim``); True when some were.

    For after a phase whose working set the next does not reuse: an in-training evaluation on a
    large lake frees ~0.4 GB of GP and map blocks that the heap would otherwise keep resident.
    """
    trim = _glibc("malloc_trim")
    if trim is None:
        return False
    trim.argtypes = [ctypes.c_size_t]
    return bool(trim(0))
