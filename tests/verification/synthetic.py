"""Synthetic measured logs shared by the verification tests.

The synthetic log is a smooth "model" drive (a few actuators near 1.7 kN
varying by tens of N at about 1 rad/s, like the paper's motion, plus a light
2x drive) sampled for 20 s at 1 kHz, with seeded Gaussian noise of σ = 1 % of
each actuator's level, the noise of the paper's measured drives.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ACTUATORS = ("1z", "2x", "2z", "3z")
LEVEL = np.array([1700.0, 20.0, 1650.0, 1750.0])
#: Noise of the synthetic log: 1 % of each actuator's level, N.
SIGMA = 0.01 * LEVEL
#: Log spacing (1 kHz) and the model's (the project's default 0.01 s), s.
H_LOG, H_MODEL = 1e-3, 1e-2
#: A lag that is no multiple of the log spacing (137.3 samples), s.
TAU = 0.1373
#: The denoised noise left in the band the default level-6 approximation keeps
#: (below 1/2⁷ of the sampling rate) is σ/√2⁶ = σ/8 for white noise; 0.16 σ
#: leaves room for the thresholds' bias and the edges, and fails if the
#: details are not thresholded (σ/√2 at level 1) or the level is not reached.
DENOISED_RMS_BOUND = 0.16


def truth(t: np.ndarray) -> np.ndarray:
    """The model drives at times t (s), shape (n, 4), N."""
    return np.column_stack(
        [
            1700.0 + 60.0 * np.sin(t),
            20.0 + 8.0 * np.sin(0.5 * t),
            1650.0 + 55.0 * np.sin(t + 0.4),
            1750.0 + 40.0 * np.sin(t) + 10.0 * np.sin(3.0 * t),
        ]
    )


def log_times() -> np.ndarray:
    return np.linspace(0.0, 20.0, 20001)


def model_times() -> np.ndarray:
    return np.linspace(0.0, 20.0, 2001)


def noisy(t: np.ndarray, seed: int = 0, lag: float = 0.0) -> np.ndarray:
    """The log: truth delayed by ``lag`` (log(t) = model(t - lag)) plus noise."""
    rng = np.random.default_rng(seed)
    return truth(t - lag) + rng.normal(size=(t.size, len(ACTUATORS))) * SIGMA


def rms(error: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(error**2, axis=0))


def write_log(path: Path, t: np.ndarray, drive: np.ndarray, names: list[str]) -> Path:
    """A CSV with a comment, a blank line and an ignored column, like a logger's."""
    lines = ["# drive log, 1 kHz", "", ",".join([" T ", "note", *names])]
    lines += [
        ",".join([repr(float(ti)), "x", *(repr(float(v)) for v in row)])
        for ti, row in zip(t, drive, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def small_log(path: Path, rows: list[str], header: str = "t,1z,2x") -> Path:
    path.write_text("\n".join([header, *rows]) + "\n", encoding="utf-8")
    return path


def good_rows(n: int = 10) -> list[str]:
    return [f"{0.1 * i!r},{1700.0 + i},{5.0 + i}" for i in range(n)]
