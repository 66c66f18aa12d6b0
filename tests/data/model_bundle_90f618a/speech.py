"""The deterministic speech-like test signal of this folder (pure numpy: shared by make_expected.py
and tests/test_bundle_compat_refloor.py)."""

import numpy as np


def speech(seed: int = 11, seconds: float = 12.0, sr: int = 16000) -> np.ndarray:
    """A deterministic speech-like signal: voiced bursts with a gliding pitch, and pauses."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * sr)) / sr
    f0 = 140 + 40 * np.sin(2 * np.pi * 0.3 * t) + 15 * np.sin(2 * np.pi * 1.7 * t)
    phase = 2 * np.pi * np.cumsum(f0) / sr
    voiced = sum(np.sin(k * phase) / k for k in range(1, 8))
    env = (np.sin(2 * np.pi * 0.45 * t) > -0.2) * (0.6 + 0.4 * np.sin(2 * np.pi * 2.3 * t) ** 2)
    return (0.3 * voiced * env + 0.003 * rng.standard_normal(t.size)).astype(np.float64)
