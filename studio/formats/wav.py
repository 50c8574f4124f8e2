"""WAV audio: 16-bit mono PCM (the speech track's sound)."""

from __future__ import annotations

import wave
from pathlib import Path

import numpy as np


def write_wav(path: Path, audio: np.ndarray, sample_rate: int) -> None:
    """Write (n,) int16 samples at ``sample_rate`` Hz as a mono WAV file."""
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(int(sample_rate))
        w.writeframes(np.ascontiguousarray(audio, dtype="<i2").tobytes())
