"""glibc's allocator thresholds, so that a process's large arrays are not mapped anew each call.

The inverse dynamics allocates and frees many arrays per call: thousands of
16 kB–1 MB ones in a study's case (2001 samples of a few columns), and dozens
of 0.8–22 MB ones in a call of 10⁵ samples. glibc serves a block above its
mmap threshold with a fresh ``mmap`` and returns it with ``munmap``, and it
hands free memory at the top of its heap back to the system beyond its trim
threshold: either way, the next call page-faults the memory in again. By
default both thresholds adapt (mmap rises to the largest block freed, up to
32 MiB, trim to twice that), which is not enough for either workload:

- Setting ``MALLOC_TRIM_THRESHOLD_`` in the environment turns the adaptation
  off. Dask's nanny starts every worker with ``MALLOC_TRIM_THRESHOLD_=65536``
  (``distributed.nanny.pre-spawn-environ``, to return memory eagerly). In such
  a worker the paper's inverse dynamics (2001 samples, preset friction) took
  12.9 ms instead of 8.9 ms, with 2.3 times the page faults.
- With the adaptive default, ``dc`` at 10⁵ samples (friction off) faulted
  about 8 000 pages in per call, some 20 ms of system time in 85 ms
  (``benchmarks/inverse_dynamics.py`` prints both allocators' figures).

:func:`tune` fixes the mmap threshold at the ceiling of glibc's adaptation
(32 MiB) and the trim threshold at one of two values:

- 64 MiB in a study worker (:data:`WORKER_TRIM_THRESHOLD`, twice the mmap
  threshold, where glibc's adaptation ends): its cases are small, and a Dask
  worker should not sit on much freed memory. The measured peak RSS per
  worker did not change.
- 1 GiB otherwise (:data:`TRIM_THRESHOLD`): the ``posture-align`` command
  before it runs (not for ``--help``), and a script calling
  ``posture_align.tune_allocator()``. A call of 10⁵ samples peaks near
  350 MB resident; with 64 MiB the heap still handed most of it back after a
  call when the process had fixed the thresholds late (8 000–9 000 faults a
  call), with 1 GiB about 700 faults a call.

Memory is only kept that the process has used: its peak resident memory does
not grow. The first call in a process sets
the thresholds; later calls return its outcome. Off glibc (macOS, Windows,
musl), or with ``POSTURE_ALIGN_MALLOC=keep`` in the environment, it does
nothing.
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
WORKER_TRIM_THRESHOLD = 2 * MMAP_THRESHOLD
#: Free memory a process other than a study worker keeps at the top of its heap, bytes.
TRIM_THRESHOLD = 2**30
#: Environment variable: ``keep`` leaves the allocator as the process started it.
ENV = "POSTURE_ALIGN_MALLOC"

#: The outcome of this process's one attempt (None: not tried yet).
_outcome: bool | None = None


def tune(trim_threshold: int = TRIM_THRESHOLD) -> bool:
    """Set glibc's mmap and trim thresholds, once per process.

    Parameters
    ----------
    trim_threshold : int
        Free bytes at the top of the heap beyond which glibc returns memory to
        the system: :data:`TRIM_THRESHOLD` (a command, a script) or
        :data:`WORKER_TRIM_THRESHOLD` (a study worker).

    Returns
    -------
    bool
        Whether they are set. Only the first call tries (``mallopt``, after
        loading the C library); later calls return its outcome.
    """
    global _outcome
    if _outcome is None:
        _outcome = _set_thresholds(trim_threshold)
    return _outcome


def _set_thresholds(trim_threshold: int) -> bool:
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
    ok = mallopt(M_TRIM_THRESHOLD, trim_threshold) == 1 and ok
    log.debug("malloc thresholds: mmap %d, trim %d bytes (%s)", MMAP_THRESHOLD, trim_threshold, ok)
    return ok


__all__ = ["ENV", "MMAP_THRESHOLD", "TRIM_THRESHOLD", "WORKER_TRIM_THRESHOLD", "tune"]
