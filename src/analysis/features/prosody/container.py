"""The prosody streams of one recording (:class:`ProsodyFeatures`), their file and summary.

What :func:`~analysis.features.prosody.extract_prosody` returns and notebook 01 saves: f^p
= [P, ΔP, I] with what it was computed from (raw pitch, raw intensity, the active utterances)
and every parameter used, written as plain ``.npz`` + json (never pickle).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from analysis.core.errors import FeatureError
from analysis.core.jsonable import to_jsonable

__all__ = ["FEATURE_NAMES", "ProsodyFeatures", "summarize"]

#: Column names of :attr:`ProsodyFeatures.features`.
FEATURE_NAMES = ("P", "dP", "I")


@dataclass
class ProsodyFeatures:
    """Prosody streams of one recording, all at 100 Hz (``PROSODY_RATE``), frame k at k·10 ms.

    Attributes
    ----------
    features : ndarray, shape (n_frames, 3), float64
        f^p = [P, ΔP, I] (§2.2): standardised over the active utterances, N(0, 1) noise elsewhere.
    rate : float
        100.0 frames/s.
    active : ndarray, shape (n_frames,), bool
        Frames inside an active utterance.
    pitch_hz : ndarray, shape (n_frames,), float64
        Raw Praat pitch in Hz, NaN where unvoiced.
    intensity_db : ndarray, shape (n_frames,), float64
        Raw intensity, dB re. full scale (:func:`~analysis.features.prosody.intensity_db`).
    params : dict
        Every parameter used, the floor/ceiling actually used, the absolute intensity threshold,
        the normalisation statistics and the source.
    utterances : ndarray, shape (n_utterances, 2), float64
        Active intervals ``[start_s, stop_s)``: frame k stands for ``[t_k − 5 ms, t_k + 5 ms)``,
        clipped to the signal.
    """

    features: np.ndarray
    rate: float
    active: np.ndarray
    pitch_hz: np.ndarray
    intensity_db: np.ndarray
    params: dict = field(default_factory=dict)
    utterances: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def n_frames(self) -> int:
        """Number of 10 ms frames."""
        return int(self.features.shape[0])

    @property
    def times(self) -> np.ndarray:
        """Frame centres in seconds, shape (n_frames,)."""
        return np.arange(self.n_frames) / self.rate

    @property
    def voiced(self) -> np.ndarray:
        """Frames with a Praat pitch value, shape (n_frames,), bool."""
        return ~np.isnan(self.pitch_hz)

    def save_npz(self, path: str | os.PathLike) -> Path:
        """Write every array and the parameters (as json) to ``path`` (``.npz``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, features=self.features, rate=np.float64(self.rate), active=self.active,
                 pitch_hz=self.pitch_hz, intensity_db=self.intensity_db,
                 utterances=self.utterances,
                 params_json=np.array(json.dumps(self.params, sort_keys=True, default=to_jsonable)))
        return path

    @classmethod
    def load_npz(cls, path: str | os.PathLike) -> "ProsodyFeatures":
        """Read what :meth:`save_npz` wrote, checking shapes.

        Raises
        ------
        FeatureError
            Missing arrays or inconsistent shapes.
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise FeatureError(f"cannot read prosody features {path}: {exc}; re-run notebook 01"
                               ) from exc
        need = ("features", "rate", "active", "pitch_hz", "intensity_db")
        missing = [k for k in need if k not in data]
        if missing:
            raise FeatureError(f"prosody file {path} lacks {missing}; re-run notebook 01")
        feats = np.asarray(data["features"], dtype=np.float64)
        n = feats.shape[0]
        if feats.ndim != 2 or feats.shape[1] != 3 or any(
                np.asarray(data[k]).shape != (n,) for k in ("active", "pitch_hz", "intensity_db")):
            raise FeatureError(f"prosody file {path} has inconsistent shapes; re-run notebook 01")
        params = json.loads(str(data["params_json"])) if "params_json" in data else {}
        utt = np.asarray(data.get("utterances", np.zeros((0, 2))), dtype=np.float64).reshape(-1, 2)
        return cls(features=feats, rate=float(data["rate"]), active=data["active"].astype(bool),
                   pitch_hz=data["pitch_hz"].astype(np.float64),
                   intensity_db=data["intensity_db"].astype(np.float64), params=params,
                   utterances=utt)



def summarize(pf: ProsodyFeatures) -> dict[str, Any]:
    """Per-recording figures for a run summary (json-ready).

    Returns
    -------
    dict
        ``n_frames``; ``duration_s``; ``voiced_fraction`` and ``active_fraction`` (of all
        frames); ``n_utterances``; ``pitch_hz`` with ``min``, ``p5``, ``median``, ``p95``,
        ``max`` of the voiced raw pitch (None when nothing is voiced); ``params``.
    """
    v = pf.pitch_hz[~np.isnan(pf.pitch_hz)]
    rng_hz = None
    if v.size:
        q = np.percentile(v, [5, 50, 95])
        rng_hz = {"min": float(v.min()), "p5": float(q[0]), "median": float(q[1]),
                  "p95": float(q[2]), "max": float(v.max())}
    return {
        "n_frames": pf.n_frames, "duration_s": float(pf.params.get("duration_s", np.nan)),
        "voiced_fraction": float(np.mean(~np.isnan(pf.pitch_hz))),
        "active_fraction": float(np.mean(pf.active)),
        "n_utterances": int(np.asarray(pf.utterances).reshape(-1, 2).shape[0]),
        "pitch_hz": rng_hz,
        "params": json.loads(json.dumps(pf.params, default=to_jsonable)),
    }
