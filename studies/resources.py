"""Bounds on what one case may ask of the machine, checked before anything is computed.

The inverse dynamics keeps every sample's kinematics, joint forces and friction
in memory: measured on the paper's machine (9 joints, elastoplastic friction)
at 10⁵–4·10⁵ samples, 2.98–3.27 kB per sample, i.e. 330–365 B per sample and
joint. :data:`BYTES_PER_SAMPLE_PER_JOINT` rounds that up; a case whose estimate
exceeds :data:`MEMORY_SHARE` of the physical memory is refused by name with the
estimate, rather than swapping or being killed after minutes of work.
"""

from __future__ import annotations

import os

from posture_align.errors import ConfigError

__all__ = ["BYTES_PER_SAMPLE_PER_JOINT", "MEMORY_SHARE", "check_samples", "physical_memory"]

#: Memory of the inverse dynamics per sample and joint, bytes (measured 330–365, rounded up).
BYTES_PER_SAMPLE_PER_JOINT = 400
#: Share of the physical memory one case may plan to use.
MEMORY_SHARE = 0.5


def physical_memory() -> int:
    """The physical memory of this computer, bytes (0 where the system does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return 0


def check_samples(samples: int, joints: int, field: str) -> None:
    """Refuse a motion whose inverse dynamics would not fit in memory.

    Parameters
    ----------
    samples : int
        Number of samples of the motion.
    joints : int
        Number of joints of the machine.
    field : str
        The configuration field that sets the sample count, for the message.

    Raises
    ------
    ConfigError
        Stating the samples, the estimate and the memory, and what to change.
    """
    memory = physical_memory()
    need = samples * joints * BYTES_PER_SAMPLE_PER_JOINT
    if memory and need > MEMORY_SHARE * memory:
        most = int(MEMORY_SHARE * memory / (joints * BYTES_PER_SAMPLE_PER_JOINT))
        raise ConfigError(
            f"{field}: {samples:,} samples would need about {need / 2**30:.3g} GiB for the "
            f"inverse dynamics ({joints * BYTES_PER_SAMPLE_PER_JOINT / 1024:.2g} kiB per "
            f"sample on this machine's {joints} joints); this computer has "
            f"{memory / 2**30:.3g} GiB, so at most about {most:,} samples: use a coarser "
            "step or split the motion"
        )
