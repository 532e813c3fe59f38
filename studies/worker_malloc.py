"""glibc's allocator thresholds in a study worker, so that the cases' arrays are not mapped anew.

A case allocates and frees thousands of arrays of 16 kB–1 MB (2001 samples
of a few columns). glibc serves those above its mmap threshold with a fresh
``mmap`` and returns them with ``munmap``, so every such array is page-faulted
in again. By default the threshold adapts (it rises to the largest block freed,
up to 32 MiB), and these arrays soon come from the heap. Setting
``MALLOC_TRIM_THRESHOLD_`` in the environment turns that adaptation off.
Dask's nanny starts every worker with ``MALLOC_TRIM_THRESHOLD_=65536``
(``distributed.nanny.pre-spawn-environ``, to return memory eagerly). In such a
worker the paper's inverse dynamics (2001 samples, preset friction) took
12.9 ms instead of 8.9 ms, with 2.3 times the page faults.

:func:`tune` fixes the thresholds at the ceiling of glibc's adaptation (mmap
32 MiB, trim 64 MiB). A heap still returns memory to the system beyond 64 MiB
free at its top, but it keeps more free memory than the adaptive default,
which settles near the largest block freed. It runs once per worker process,
before its first batch. Off glibc (macOS, Windows, musl), or with
``POSTURE_ALIGN_MALLOC=keep`` in the worker's environment, it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os

log = logging.getLogger(__name__)

#: glibc's ``mallopt`` parameters (malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: Where glibc's own adaptation ends on a 64-bit machine: 32 MiB, and twice that to trim.
MMAP_THRESHOLD = 32 * 2**20
TRIM_THRESHOLD = 2 * MMAP_THRESHOLD
#: Environment variable: ``keep`` leaves the allocator as the process started it.
ENV = "POSTURE_ALIGN_MALLOC"

#: The outcome of this process's one attempt (None: not tried yet).
_outcome: bool | None = None


def tune() -> bool:
    """Set glibc's mmap and trim thresholds, once per process.

    Returns
    -------
    bool
        Whether they are set. Only the first call tries (``mallopt``, after
        loading the C library); later calls return its outcome.
    """
    global _outcome
    if _outcome is None:
        _outcome = _set_thresholds()
    return _outcome


def _set_thresholds() -> bool:
    """Call ``mallopt`` for both thresholds; False off glibc or with ``keep``."""
    if os.environ.get(ENV, "").strip().lower() == "keep":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc: nothing to tune
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok = mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
    ok = mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1 and ok
    log.debug("malloc thresholds: mmap %d, trim %d bytes (%s)", MMAP_THRESHOLD, TRIM_THRESHOLD, ok)
    return ok


__all__ = ["ENV", "MMAP_THRESHOLD", "TRIM_THRESHOLD", "tune"]
