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
  7 000–9 000 pages in per call, some 20 ms of system time in 85–95 ms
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
  call (8 000–9 000 faults a call when the thresholds were fixed late in the
  process), with 1 GiB fixed at the start between none and a few hundred.

The price is memory: what the process has freed stays resident, up to the
trim threshold at the top of its heap, and with the mmap threshold fixed,
blocks up to 32 MiB come from the heap, where a hole below a live block is
never returned. The peak can grow a little: at 2 × 10⁵ samples one review
measured 562 MiB against 531–533 MiB with glibc's defaults, at 10⁵ no clear
difference. A later call with another threshold sets that one (the last call
wins); with the same one it returns at once. Off glibc (macOS, Windows,
musl), or with ``POSTURE_ALIGN_MALLOC=keep`` in the environment, it does
nothing.
"""

from __future__ import annotations

import ctypes
import logging
import os
from collections.abc import Callable
from typing import Literal

from posture_align.errors import ConfigError

log = logging.getLogger(__name__)

#: glibc's ``mallopt`` parameters (malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: Where glibc's own adaptation ends on a 64-bit machine: 32 MiB, and twice that to trim.
MMAP_THRESHOLD = 32 * 2**20
WORKER_TRIM_THRESHOLD = 2 * MMAP_THRESHOLD
#: Free memory a process other than a study worker keeps at the top of its heap, bytes.
TRIM_THRESHOLD = 2**30
#: The largest threshold ``mallopt`` takes (a C ``int``).
INT_MAX = 2**31 - 1
#: Environment variable: ``keep`` leaves the allocator as the process started it.
ENV = "POSTURE_ALIGN_MALLOC"

#: glibc's ``mallopt``, once looked up (None: not yet; False: there is none, or ``keep``).
_mallopt: Callable[[int, int], int] | Literal[False] | None = None
#: The trim threshold this process has set, bytes (None: none yet).
_trim: int | None = None


def tune(trim_threshold: int = TRIM_THRESHOLD) -> bool:
    """Set glibc's mmap threshold and the given trim threshold for this process.

    Parameters
    ----------
    trim_threshold : int
        Free bytes at the top of the heap beyond which glibc returns memory to
        the system: :data:`TRIM_THRESHOLD` (a command, a script) or
        :data:`WORKER_TRIM_THRESHOLD` (a study worker).

    Returns
    -------
    bool
        Whether the thresholds are now as asked. The C library is looked up
        once per process (a failure is not retried); a call asking for the
        threshold already set returns at once, one asking for another sets it.

    Raises
    ------
    ConfigError
        For a threshold that is not a whole number from 0 to 2³¹ − 1.
    """
    global _trim
    if (
        not isinstance(trim_threshold, int)
        or isinstance(trim_threshold, bool)
        or not 0 <= trim_threshold <= INT_MAX
    ):
        raise ConfigError(
            f"trim_threshold: {trim_threshold!r}; expected a whole number of bytes from 0 "
            f"to {INT_MAX} (glibc takes a C int), e.g. {TRIM_THRESHOLD}"
        )
    if _trim == trim_threshold:
        return True
    mallopt = _load()
    if mallopt is None:
        return False
    ok = (_trim is not None or mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1) and (
        mallopt(M_TRIM_THRESHOLD, trim_threshold) == 1
    )
    log.debug("malloc thresholds: mmap %d, trim %d bytes (%s)", MMAP_THRESHOLD, trim_threshold, ok)
    if ok:
        _trim = trim_threshold
    return ok


def _load() -> Callable[[int, int], int] | None:
    """The process's ``mallopt``, looked up once; None off glibc or with ``keep``."""
    global _mallopt
    if _mallopt is None:
        _mallopt = False
        if os.environ.get(ENV, "").strip().lower() != "keep":
            try:  # the symbols the process has loaded: libc's among them, no ldconfig run
                function = ctypes.CDLL(None).mallopt
            except (OSError, AttributeError, TypeError):  # not glibc: nothing to tune
                function = None
            if function is not None:
                function.argtypes = [ctypes.c_int, ctypes.c_int]
                function.restype = ctypes.c_int
                _mallopt = function
    return _mallopt if _mallopt is not False else None


__all__ = ["ENV", "MMAP_THRESHOLD", "TRIM_THRESHOLD", "WORKER_TRIM_THRESHOLD", "tune"]
