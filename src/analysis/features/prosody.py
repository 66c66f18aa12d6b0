"""Prosody features f^p = [P, ΔP, I] at 100 Hz (§2.2 of Sargin et al., ICASSP 2007).

The paper's recipe, and the choices this module makes where it is silent:

1. **Time grid.** Frame ``k`` of every stream is centred at ``t_k = k · 10 ms`` (sample
   ``round(k · sr · 0.01)``, sample ``n`` being at ``n / sr``); ``n_frames = floor(duration / 10 ms)``.
2. **Pitch** by the autocorrelation method, Praat's ``To Pitch (ac)`` through parselmouth, time
   step 10 ms. The sound handed to Praat is zero-padded so that Praat's own frame centres fall
   exactly on ``t_k`` (Praat centres its frame train on the signal, which would otherwise offset it
   by a duration-dependent fraction of a frame); the contour is then read at ``t_k`` by
   :func:`_sample_pitch_on_grid`, which is the identity when aligned and a linear interpolation
   (nearest frame decides voicing) otherwise.
3. **Pitch floor / ceiling**: numbers, or ``"auto"`` (default): the two-pass method of De Looze &
   Hirst (2008, *Detecting changes in key and range for the automatic modelling and coding of
   intonation*, Speech Prosody): a first pass with 50–700 Hz, then
   ``floor = 0.75 · q25`` and ``ceiling = 1.5 · q75`` of the first-pass voiced F0
   (``ceiling_factor=2.5`` gives Hirst's variant for expressive speech). The first pass runs with a
   50 ms time step (``auto_time_step``): it only estimates two quartiles — on the shared real
   clips the resulting floor/ceiling move by < 2 % against a 10 ms first pass — and it keeps the
   whole extraction ≥ 100× real time on one core (the first pass is then ~15 % of the cost). :data:`PITCH_PRESETS` holds usual per-voice ranges for manifests to refer to.
4. **Intensity**: ``E_k = Σ_j w_j x²[c_k + j]`` with ``w`` a 32 ms Kaiser window, β = 20, centred
   on sample ``c_k`` (odd length ``2·round(0.016·sr) + 1`` so that it has a centre sample; the
   tails of a β = 20 Kaiser window are ~1e-8, so 512 vs 513 taps is immaterial), the signal
   zero-padded at the edges. Raw intensity ``intensity_db = 10·log10(E_k / Σ w)``: dB re. full
   scale squared (a ±1 constant reads 0 dB, a full-scale sine −3.01 dB), floored at
   :data:`INTENSITY_FLOOR_DB`. The feature is dB by default, ``intensity_scale="linear"`` uses
   ``E_k / Σ w``.
5. **Active utterances**: a frame is *loud* when its intensity is above the threshold
   ``max(q99 − silence_threshold_db, min(noise_floor + noise_margin_db, q99 − speech_range_db))``,
   ``q99`` the 99th percentile of ``intensity_db`` (the speech peak level) and ``noise_floor`` its
   ``noise_floor_percentile``-th percentile (the level of the pauses). The first term alone (25 dB
   below the peak) suits clean recordings, whose pauses sit 40–70 dB below speech, but it finds
   no pauses when the background is only ~28 dB below the peak: on the styletalk andrew_* clips
   (noise floor ≈ −41 dB, q99 ≈ −16 dB re. full scale) it read 98.8 % and 99.1 % of frames as
   active. The second term puts the threshold a fixed margin above the noise floor instead, and
   the larger of the two wins, so clean recordings are unchanged (both terms measured on the demo
   speaker and on KristiNoem / reagan: the peak term is the larger). Choice of 10th percentile +
   6 dB, measured on the four styletalk clips against the long pauses that voicing shows (runs
   of ≥ 0.3 s without a voiced frame): andrew_clip_1 86 % active, 3/3 such pauses found;
   andrew_clip_2 86 %, 7/7 (5th percentile + 6 dB found 6/7; + 4 dB 3/7); KristiNoem 85 %, 6/6,
   and reagan 70 %, 10/11, as before. It assumes at least ~10 % of a recording is pause; with
   fewer, the 10th percentile is quiet speech; the cap ``q99 − speech_range_db`` (15 dB) keeps
   the noise-floor term from ever calling frames within 15 dB of the peak a pause (without it,
   continuous voicing without any pause, whose intensity spans only a few dB, read as no speech
   at all), and soft consonants cut below it are put back by the pause closing. Quieter runs shorter than ``min_pause_s`` between
   loud runs are closed (stop closures are not pauses); loud runs shorter than
   ``min_utterance_s`` and runs with less than ``min_voiced_s`` of voiced frames (breaths,
   clicks, noise) are dropped. The rest are the active utterances (mask and intervals).
6. **P**: raw pitch (Hz, or semitones re. 100 Hz with ``pitch_unit="semitones"``) restricted to
   the active utterances; unvoiced frames *inside* an utterance are linearly interpolated
   between the surrounding voiced frames, leading/trailing unvoiced frames hold the nearest voiced
   value (voiced frames outside the active utterances are ignored); mean over active frames
   removed; then a zero-phase Butterworth low-pass (``scipy.signal.sosfiltfilt``'s filter and
   padding, computed here by :func:`zero_phase_lowpass`; order
   ``lowpass_order``, cut-off ``lowpass_hz`` = 5 Hz by default: prosodic patterns span several
   syllables, ≈ 4–5 syllables/s) applied to each utterance separately, so that no filter smears
   one utterance into the next.
7. **ΔP**: ``numpy.gradient`` of the processed P (per frame, central differences, one-sided at
   utterance edges), computed within each utterance.
8. **Scaling and gap fill**: each of P, ΔP, I is standardised to zero mean, unit variance over the
   active frames (the paper's N(0, 1) fill between utterances implies features on a unit scale);
   every frame outside the active utterances gets independent N(0, 1) noise from ``rng`` in all
   three columns (ΔP too, rather than the derivative of noise, which would have variance 1/2).
   That draw, ``rng.standard_normal((n_inactive, 3))``, is the only randomness.
"""

from __future__ import annotations

import functools
import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from analysis.core.errors import AnalysisWarning, AudioError, FeatureError

#: Frame rate of the prosody streams, Hz (10 ms hop).
PROSODY_RATE = 100.0
#: Frame hop, seconds.
HOP_S = 1.0 / PROSODY_RATE
#: Intensity window length (s) and Kaiser β, §2.2.
INTENSITY_WINDOW_S = 0.032
KAISER_BETA = 20.0
#: Floor of the raw intensity, dB re. full scale (digital silence).
INTENSITY_FLOOR_DB = -100.0
#: Column names of :attr:`ProsodyFeatures.features`.
FEATURE_NAMES = ("P", "dP", "I")
#: First-pass range of the automatic floor/ceiling (De Looze & Hirst 2008), Hz.
AUTO_FIRST_PASS = (50.0, 700.0)
#: Usual pitch ranges (floor, ceiling) in Hz, for manifests that name a voice type.
PITCH_PRESETS = {"male": (75.0, 300.0), "female": (100.0, 500.0), "child": (150.0, 700.0),
                 "wide": (75.0, 600.0)}

#: Every parameter of :func:`extract_prosody` with its default.
DEFAULT_PARAMS: dict[str, Any] = {
    "pitch_floor": "auto",          # Hz, or "auto" (two-pass), or a PITCH_PRESETS name
    "pitch_ceiling": "auto",        # Hz, or "auto"
    "floor_factor": 0.75,           # auto: floor = floor_factor · q25
    "ceiling_factor": 1.5,          # auto: ceiling = ceiling_factor · q75 (2.5 for expressive speech)
    "auto_time_step": 0.05,         # s, time step of the first pass
    "auto_min_voiced": 5,           # first-pass voiced frames needed, else fallback 75–600 Hz
    "voicing_threshold": 0.45,      # Praat To Pitch (ac) defaults from here on
    "praat_silence_threshold": 0.03,
    "octave_cost": 0.01,
    "octave_jump_cost": 0.35,
    "voiced_unvoiced_cost": 0.14,
    "max_candidates": 15,
    "very_accurate": False,
    "silence_threshold_db": 25.0,   # dB below the 99th percentile of intensity
    "noise_floor_percentile": 10.0,  # percentile of intensity taken as the noise floor
    "noise_margin_db": 6.0,         # loud = also this far above the noise floor; None = off
    "speech_range_db": 15.0,        # ... but the noise term never rises above q99 − this
    "min_pause_s": 0.2,             # shorter pauses inside an utterance are closed
    "min_utterance_s": 0.1,         # shorter loud runs are dropped
    "min_voiced_s": 0.03,           # an utterance needs this much voiced time
    "pitch_unit": "hz",             # "hz" or "semitones" (re. 100 Hz)
    "lowpass_hz": 5.0,              # pitch low-pass cut-off, Hz; None = no filter
    "lowpass_order": 4,             # Butterworth order (doubled by the forward-backward pass)
    "intensity_scale": "db",        # "db" or "linear"
}


@dataclass
class ProsodyFeatures:
    """Prosody streams of one recording, all at :data:`PROSODY_RATE`, frame k at k·10 ms.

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
        Raw intensity, dB re. full scale (see module docstring).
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
                 params_json=np.array(json.dumps(self.params, sort_keys=True, default=_jsonable)))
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


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to json")


# --------------------------------------------------------------------------------------------
# input


def _load_audio(audio: Any, sr: float | None) -> tuple[np.ndarray, float, str, list[str]]:
    """Samples (float64, 1-D), rate, a name for messages and conversion notes."""
    if isinstance(audio, (str, os.PathLike)):
        path = Path(audio)
        if not path.is_file():
            raise AudioError(f"audio file {path} not found: check the manifest path")
        try:
            from analysis.corpus.io import read_wav
        except ImportError:  # pragma: no cover - corpus.io is part of the package
            read_wav = None
        if read_wav is not None:
            x, rate, notes = read_wav(path, target_sr=16000)
        else:  # pragma: no cover
            x, rate, notes = _read_wav_scipy(path)
        return np.asarray(x, dtype=np.float64), float(rate), str(path), list(notes)
    if sr is None:
        raise AudioError("audio given as an array needs its sampling rate: pass sr=<Hz>")
    try:
        sr = float(sr)
    except (TypeError, ValueError):
        raise AudioError(f"sr={sr!r} is not a number: pass the sampling rate in Hz") from None
    if not (sr > 0 and math.isfinite(sr)):
        raise AudioError(f"sr={sr!r} must be a positive sampling rate in Hz")
    x = np.asarray(audio)
    if x.ndim != 1:
        raise AudioError(f"audio array has shape {x.shape}: pass a 1-D mono signal "
                         "(mix channels down first, e.g. x.mean(axis=1))")
    if np.issubdtype(x.dtype, np.integer):
        x = x.astype(np.float64) / float(2 ** (8 * x.dtype.itemsize - 1))
    elif not np.issubdtype(x.dtype, np.floating):
        raise AudioError(f"audio array has dtype {x.dtype}: pass float or integer samples")
    return x.astype(np.float64, copy=False), sr, "<array>", []


def _read_wav_scipy(path: Path) -> tuple[np.ndarray, float, list[str]]:  # pragma: no cover
    from scipy.io import wavfile
    try:
        rate, data = wavfile.read(str(path))
    except Exception as exc:
        raise AudioError(f"cannot decode audio file {path}: {exc}; re-export it as PCM wav"
                         ) from exc
    x = np.asarray(data)
    if np.issubdtype(x.dtype, np.integer):
        x = x.astype(np.float64) / float(2 ** (8 * x.dtype.itemsize - 1))
    if x.ndim == 2:
        x = x.mean(axis=1)
    return x.astype(np.float64), float(rate), []


def _check_samples(x: np.ndarray, sr: float, name: str) -> None:
    if x.size == 0:
        raise AudioError(f"audio {name} is empty (0 samples): check the file or the slice")
    bad = np.count_nonzero(~np.isfinite(x))
    if bad:
        raise AudioError(f"audio {name} has {bad} NaN or infinite samples: repair or re-export it")
    if x.size / sr < INTENSITY_WINDOW_S:
        raise AudioError(f"audio {name} lasts {1e3 * x.size / sr:.1f} ms, shorter than one "
                         f"{1e3 * INTENSITY_WINDOW_S:.0f} ms analysis window: use a longer clip")
    n_runs = _count_clipped_runs(x)
    if n_runs:
        warnings.warn(f"audio {name} looks clipped ({n_runs} runs of ≥ 3 samples at the peak "
                      "amplitude): pitch and intensity of the loudest parts are unreliable; "
                      "re-record at a lower gain if you can", AnalysisWarning, stacklevel=3)


def _count_clipped_runs(x: np.ndarray, min_run: int = 3) -> int:
    """Runs of ≥ ``min_run`` consecutive samples at the positive or the negative peak."""
    hi, lo = float(np.max(x)), float(np.min(x))
    if hi == lo:
        return 0
    # each polarity on its own (int16 clips at +32767 and −32768)
    at = np.zeros(x.shape, bool)
    if hi > 0:
        at |= x >= hi * (1.0 - 1e-9)
    if lo < 0:
        at |= x <= lo * (1.0 - 1e-9)
    if np.count_nonzero(at) < min_run:
        return 0
    starts, stops = _runs(at)
    return int(np.count_nonzero(stops - starts >= min_run))


def _resolve_params(params: Mapping[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(params) - set(DEFAULT_PARAMS))
    if unknown:
        raise FeatureError(f"unknown prosody parameter(s) {unknown}; known: "
                           f"{sorted(DEFAULT_PARAMS)}")
    p = {**DEFAULT_PARAMS, **params}
    fl, ce = p["pitch_floor"], p["pitch_ceiling"]
    if isinstance(fl, str) and fl in PITCH_PRESETS:
        if ce not in ("auto", None, fl):
            raise FeatureError(f"pitch_floor={fl!r} names a preset; leave pitch_ceiling unset")
        p["pitch_floor"], p["pitch_ceiling"] = PITCH_PRESETS[fl]
    for key in ("pitch_floor", "pitch_ceiling"):
        v = p[key]
        if isinstance(v, str):
            if v != "auto":
                raise FeatureError(f"{key}={v!r}: give Hz, 'auto' or one of {sorted(PITCH_PRESETS)}")
        elif not _is_pos(v):
            raise FeatureError(f"{key}={v!r} must be a positive frequency in Hz or 'auto'")
    fl, ce = p["pitch_floor"], p["pitch_ceiling"]
    if not isinstance(fl, str) and not isinstance(ce, str) and fl >= ce:
        raise FeatureError(f"pitch_floor={fl} Hz must be below pitch_ceiling={ce} Hz")
    for key in ("floor_factor", "ceiling_factor", "auto_time_step", "silence_threshold_db",
                "lowpass_order", "speech_range_db"):
        if not _is_pos(p[key]):
            raise FeatureError(f"{key}={p[key]!r} must be a positive number")
    pct = p["noise_floor_percentile"]
    if not (_is_num(pct) and 0 <= pct < 99):
        raise FeatureError(f"noise_floor_percentile={pct!r} must be a percentile in [0, 99)")
    if p["noise_margin_db"] is not None and not _is_num(p["noise_margin_db"]):
        raise FeatureError(f"noise_margin_db={p['noise_margin_db']!r} must be a number of dB or "
                           "None (peak-relative threshold only)")
    for key in ("min_pause_s", "min_utterance_s", "min_voiced_s"):
        if not (_is_num(p[key]) and p[key] >= 0):
            raise FeatureError(f"{key}={p[key]!r} must be a duration ≥ 0 in seconds")
    if p["lowpass_hz"] is not None and not (_is_pos(p["lowpass_hz"])
                                            and p["lowpass_hz"] < PROSODY_RATE / 2):
        raise FeatureError(f"lowpass_hz={p['lowpass_hz']!r} must be None or in (0, 50) Hz "
                           "(the prosody stream is sampled at 100 Hz)")
    if p["pitch_unit"] not in ("hz", "semitones"):
        raise FeatureError(f"pitch_unit={p['pitch_unit']!r}: use 'hz' or 'semitones'")
    if p["intensity_scale"] not in ("db", "linear"):
        raise FeatureError(f"intensity_scale={p['intensity_scale']!r}: use 'db' or 'linear'")
    for key in ("voicing_threshold", "praat_silence_threshold", "octave_cost",
                "octave_jump_cost", "voiced_unvoiced_cost"):
        if not _is_num(p[key]):
            raise FeatureError(f"{key}={p[key]!r} must be a number (Praat To Pitch (ac))")
    mc = p["max_candidates"]
    if not (isinstance(mc, (int, np.integer)) and not isinstance(mc, bool) and mc >= 2):
        raise FeatureError(f"max_candidates={mc!r} must be an integer ≥ 2 (Praat To Pitch (ac))")
    if not isinstance(p["very_accurate"], (bool, np.bool_)):
        raise FeatureError(f"very_accurate={p['very_accurate']!r} must be True or False")
    p["lowpass_order"] = int(p["lowpass_order"])
    return p


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) \
        and math.isfinite(float(v))


def _is_pos(v: Any) -> bool:
    return _is_num(v) and float(v) > 0


# --------------------------------------------------------------------------------------------
# building blocks


def n_frames_for(n_samples: int, sr: float) -> int:
    """Number of 10 ms frames of a signal: ``floor(duration / 10 ms)`` (frame k at k·10 ms)."""
    return int(math.floor(n_samples / (sr * HOP_S) + 1e-9))


@functools.lru_cache(maxsize=8)
def _kaiser(n: int) -> np.ndarray:
    w = np.kaiser(n, KAISER_BETA)
    w.flags.writeable = False
    return w


def kaiser_window(sr: float) -> np.ndarray:
    """The 32 ms, β = 20 Kaiser window of §2.2, odd length ``2·round(0.016·sr) + 1``.

    ``numpy.kaiser`` (symmetric, the same window as ``scipy.signal.windows.kaiser(n, β,
    sym=True)``; it spares the first call importing ``scipy.signal``, ~0.7 s of CPU). Cached
    per length and read-only.
    """
    half = int(round(INTENSITY_WINDOW_S / 2 * sr))
    return _kaiser(2 * half + 1)


@functools.lru_cache(maxsize=16)
def butter_lowpass_response(order: int, cutoff_hz: float, fs: float
                            ) -> tuple[np.ndarray, float, int]:
    """Impulse response of the digital Butterworth low-pass of ``scipy.signal.butter``.

    The same filter as ``butter(order, cutoff_hz, fs=fs, output="sos")`` (analog prototype
    poles ``−exp(iπm / 2N)``, pre-warped bilinear transform, zeros at z = −1, unit gain at DC),
    run as its cascade of second-order sections (one first-order section for odd orders) on a
    unit impulse until the remaining tail is below 1e-17 of the response's sum of magnitudes
    (bounded by the slowest pole: 314 samples for order 4 at 5 Hz / 100 Hz).

    Returns
    -------
    h : ndarray, shape (n_taps,), read-only
    gain : float
        The DC gain ``H(1)`` (1 up to rounding), exact, for the infinite constant history that
        :func:`zero_phase_lowpass` assumes before the signal.
    n_sections : int
        Number of sections (``scipy.signal.sosfiltfilt``'s default pad length is
        ``3 · (2 · n_sections + 1)``).
    """
    order = int(order)
    m = np.arange(-order + 1, order, 2)
    proto = -np.exp(1j * np.pi * m / (2 * order))
    warped = 4.0 * math.tan(math.pi * cutoff_hz / fs)  # 2 · fs' · tan(π Wn / 2), fs' = 2
    pa = warped * proto
    pd = (4.0 + pa) / (4.0 - pa)
    k = float(np.real(warped ** order / np.prod(4.0 - pa)))
    # sections: conjugate pairs (upper half plane), then the real pole of an odd order
    pairs = pd[np.imag(pd) > 1e-12]
    real = pd[np.abs(np.imag(pd)) <= 1e-12].real
    sections = [(1.0, 2.0, 1.0, -2.0 * z.real, abs(z) ** 2) for z in pairs]
    sections += [(1.0, 1.0, 0.0, -float(r), 0.0) for r in real]
    gain = k
    for b0, b1, b2, a1, a2 in sections:
        gain *= (b0 + b1 + b2) / (1.0 + a1 + a2)
    radius = float(np.max(np.abs(pd)))
    n = int(math.ceil(-41.0 / math.log10(radius) * 0.5 + 8 * order)) if radius > 0 else 8 * order
    while True:
        x = [0.0] * n
        x[0] = k
        for b0, b1, b2, a1, a2 in sections:
            y = [0.0] * n
            x1 = x2 = y1 = y2 = 0.0
            for i in range(n):
                xi = x[i]
                yi = b0 * xi + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2
                y[i] = yi
                x2, x1, y2, y1 = x1, xi, y1, yi
            x = y
        h = np.asarray(x)
        tail = np.abs(h[-max(8, n // 8):]).sum()
        if tail < 1e-17 * np.abs(h).sum():
            break
        n *= 2
    h.flags.writeable = False
    return h, float(gain), len(sections)


def zero_phase_lowpass(x: np.ndarray, h: np.ndarray, gain: float, padlen: int) -> np.ndarray:
    """Forward-backward filtering as ``scipy.signal.sosfiltfilt(sos, x, padtype="odd", padlen)``.

    ``x`` is extended at both ends by odd reflection over ``padlen`` samples; each pass starts
    from the steady state of a constant input equal to its first sample (sosfiltfilt's
    ``sosfilt_zi · x[0]``), i.e. it is the convolution with the impulse response ``h`` of the
    signal preceded by that constant forever, the constant's infinite history contributing
    ``x[0] · (gain − Σ_{k ≤ n} h_k)`` at sample n. Agrees with scipy to ~1e-15 (tests), and is a
    few plain ``numpy.convolve`` calls: no ``scipy.signal`` import, no per-call linear solve.
    """
    x = np.asarray(x, dtype=np.float64)
    if padlen > 0:
        x = np.concatenate([2 * x[0] - x[padlen:0:-1], x, 2 * x[-1] - x[-2:-padlen - 2:-1]])
    y = _causal_from_steady_state(x, h, gain)
    y = _causal_from_steady_state(y[::-1], h, gain)[::-1]
    return y[padlen:x.size - padlen] if padlen > 0 else y


def _causal_from_steady_state(x: np.ndarray, h: np.ndarray, gain: float) -> np.ndarray:
    n = x.size
    y = np.convolve(x, h)[:n]
    cum = np.cumsum(h)
    hist = np.full(n, gain - cum[-1]) if n > h.size else gain - cum[:n]
    if n > h.size:
        hist[:h.size] = gain - cum
    return y + x[0] * hist


def windowed_energy(x: np.ndarray, sr: float, n_frames: int | None = None,
                    chunk: int = 2048) -> np.ndarray:
    """Kaiser-weighted energy ``E_k = Σ_j w_j x²[c_k + j]`` per 10 ms frame (§2.2).

    Parameters
    ----------
    x : ndarray, shape (n_samples,)
        Samples, full scale ±1.
    sr : float
        Sampling rate, Hz.
    n_frames : int, optional
        Default :func:`n_frames_for`.

    Returns
    -------
    ndarray, shape (n_frames,), float64
        Linear energy (full-scale² · samples); frame k is centred on sample ``round(k·sr·0.01)``,
        the signal is zero-padded at both ends.
    """
    x = np.asarray(x, dtype=np.float64)
    w = kaiser_window(sr)
    half = (w.size - 1) // 2
    if n_frames is None:
        n_frames = n_frames_for(x.size, sr)
    centres = np.round(np.arange(n_frames) * sr * HOP_S).astype(np.int64)
    need = int(centres[-1]) + half + 1 if n_frames else 0
    x2 = np.zeros(max(need, x.size) + 2 * half + 1)
    x2[half:half + x.size] = x * x
    hop = sr * HOP_S
    if n_frames and hop == int(hop):
        # integral hop (160 samples at 16 kHz): frame k's window starts at k · hop, so one
        # strided view holds every window without the fancy-indexed copies below (3.5× faster)
        frames = np.lib.stride_tricks.as_strided(
            x2, shape=(n_frames, w.size), strides=(int(hop) * x2.strides[0], x2.strides[0]),
            writeable=False)
        return frames @ w
    view = np.lib.stride_tricks.sliding_window_view(x2, w.size)
    out = np.empty(n_frames)
    for s in range(0, n_frames, chunk):
        out[s:s + chunk] = view[centres[s:s + chunk]] @ w
    return out


def intensity_db(x: np.ndarray, sr: float, n_frames: int | None = None) -> np.ndarray:
    """Raw intensity ``10·log10(E_k / Σ w)`` in dB re. full scale, floored at -100 dB."""
    e = windowed_energy(x, sr, n_frames) / kaiser_window(sr).sum()
    return 10.0 * np.log10(np.maximum(e, 10.0 ** (INTENSITY_FLOOR_DB / 10.0)))


def _aligned_sound(x: np.ndarray, sr: float, window_s: float):
    """A parselmouth Sound, zero-padded so that Praat's frames fall on k·10 ms.

    Praat places ``n = floor((D − W)/Δ) + 1`` frames centred on the sound: the first at
    ``x_min + D/2 − (n − 1)Δ/2``. We pad ``a`` zeros before (so that a frame at t = 0 fits) and
    search the pad after (one frame period of candidates) that makes the first centre a multiple
    of Δ. If none does (``2·sr·Δ`` not an integer), the contour is interpolated instead.
    """
    import parselmouth
    a = int(math.ceil(window_s / 2 * sr)) + 2
    n = x.size
    xmin = -(a + 0.5) / sr
    best_b = a
    for b in range(a, a + int(math.ceil(2 * sr * HOP_S)) + 2):
        dur = (n + a + b) / sr
        nf = math.floor((dur - window_s) / HOP_S + 1e-9) + 1
        t1 = xmin + 0.5 * dur - 0.5 * (nf - 1) * HOP_S
        k = t1 / HOP_S
        if abs(k - round(k)) < 1e-6:
            best_b = b
            break
    padded = np.concatenate([np.zeros(a), x, np.zeros(best_b)])
    # parselmouth: sample i of the padded sound sits at start_time + (i + ½)/sr
    return parselmouth.Sound(padded, sampling_frequency=sr, start_time=xmin)


def _praat_pitch(sound, floor: float, ceiling: float, time_step: float,
                 p: Mapping[str, Any], name: str = "<array>") -> tuple[np.ndarray, np.ndarray]:
    """Praat To Pitch (ac): frame times (s) and F0 (Hz, 0 = unvoiced)."""
    import parselmouth
    try:
        pitch = _to_pitch(sound, floor, ceiling, time_step, p)
    except parselmouth.PraatError as exc:
        raise FeatureError(f"Praat To Pitch (ac) failed on {name} with floor {floor:.1f} Hz, "
                           f"ceiling {ceiling:.1f} Hz: {str(exc).strip()}; check the pitch "
                           "range and the Praat parameters") from exc
    return np.asarray(pitch.xs(), dtype=np.float64), pitch.selected_array["frequency"].astype(
        np.float64)


def _to_pitch(sound, floor: float, ceiling: float, time_step: float, p: Mapping[str, Any]):
    return sound.to_pitch_ac(
        time_step=time_step, pitch_floor=floor, max_number_of_candidates=int(p["max_candidates"]),
        very_accurate=bool(p["very_accurate"]), silence_threshold=p["praat_silence_threshold"],
        voicing_threshold=p["voicing_threshold"], octave_cost=p["octave_cost"],
        octave_jump_cost=p["octave_jump_cost"], voiced_unvoiced_cost=p["voiced_unvoiced_cost"],
        pitch_ceiling=ceiling)


def _sample_pitch_on_grid(xs: np.ndarray, f0: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Pitch at the instants ``grid`` (s) from Praat frames at ``xs`` (uniform step).

    The nearest Praat frame decides voicing; a voiced value is the linear interpolation of the
    two neighbouring frames when both are voiced, else the nearest frame's value. Exact (no
    interpolation) when the grid coincides with ``xs``. Outside the frames: unvoiced.

    Returns
    -------
    ndarray, shape grid.shape, Hz, NaN where unvoiced.
    """
    out = np.full(grid.shape, np.nan)
    if xs.size == 0:
        return out
    step = xs[1] - xs[0] if xs.size > 1 else HOP_S
    pos = (grid - xs[0]) / step
    near = np.rint(pos).astype(np.int64)
    inside = (near >= 0) & (near < xs.size)
    i0 = np.clip(np.floor(pos).astype(np.int64), 0, xs.size - 1)
    i1 = np.clip(i0 + 1, 0, xs.size - 1)
    frac = np.clip(pos - i0, 0.0, 1.0)
    nearc = np.clip(near, 0, xs.size - 1)
    f_near = f0[nearc]
    both = (f0[i0] > 0) & (f0[i1] > 0)
    val = np.where(both, f0[i0] * (1 - frac) + f0[i1] * frac, f_near)
    ok = inside & (f_near > 0)
    out[ok] = val[ok]
    return out


def _grid_offset(xs: np.ndarray, grid: np.ndarray) -> float:
    """Largest distance (s) from a grid instant to the nearest Praat frame centre."""
    if xs.size < 2:
        return float("nan")
    pos = (grid - xs[0]) / (xs[1] - xs[0])
    return float(np.max(np.abs(pos - np.rint(pos))) * (xs[1] - xs[0]))


def auto_pitch_range(sound, p: Mapping[str, Any], name: str = "<array>"
                     ) -> tuple[float, float, dict]:
    """Two-pass floor/ceiling (De Looze & Hirst 2008): ``0.75·q25``, ``1.5·q75`` of a 50–700 Hz pass.

    Returns floor, ceiling (Hz) and a dict of what was measured. Falls back to 75–600 Hz with an
    :class:`AnalysisWarning` when the first pass finds fewer than ``auto_min_voiced`` voiced frames.
    """
    _, f0 = _praat_pitch(sound, AUTO_FIRST_PASS[0], AUTO_FIRST_PASS[1],
                         float(p["auto_time_step"]), p, name)
    v = f0[f0 > 0]
    info: dict[str, Any] = {"auto_first_pass_hz": list(AUTO_FIRST_PASS),
                            "auto_first_pass_voiced": int(v.size)}
    if v.size < int(p["auto_min_voiced"]):
        warnings.warn(f"automatic pitch range for {name}: only {v.size} voiced frames in the "
                      "50–700 Hz first pass; using 75–600 Hz (set pitch_floor/pitch_ceiling)",
                      AnalysisWarning, stacklevel=3)
        return 75.0, 600.0, {**info, "auto_fallback": True}
    q25, q75 = np.percentile(v, [25, 75])
    floor = float(p["floor_factor"]) * float(q25)
    ceiling = float(p["ceiling_factor"]) * float(q75)
    return floor, ceiling, {**info, "auto_q25_hz": float(q25), "auto_q75_hz": float(q75),
                            "auto_fallback": False}


def speaker_pitch_range(audios: Any, sr: float | None = None, **params: Any
                        ) -> tuple[float, float]:
    """One speaker's pitch floor and ceiling from several recordings (two-pass, pooled).

    The first pass (50–700 Hz, ``auto_time_step``) runs on every recording and the quartiles are
    taken over the pooled voiced frames, so a speaker gets one range (§5: one speaker) instead of
    one per recording. Pass the result as ``pitch_floor=``, ``pitch_ceiling=`` to
    :func:`extract_prosody`.

    Parameters
    ----------
    audios : sequence of (path or ndarray)
        Arrays share the rate ``sr``.
    **params
        ``floor_factor``, ``ceiling_factor``, ``auto_time_step`` and the Praat settings.

    Returns
    -------
    floor, ceiling : float, Hz

    Raises
    ------
    FeatureError
        No recordings, or fewer than ``auto_min_voiced`` voiced first-pass frames in all of them.
    """
    p = _resolve_params(params)
    audios = list(audios) if not isinstance(audios, (str, os.PathLike, np.ndarray)) else [audios]
    if not audios:
        raise FeatureError("speaker_pitch_range needs at least one recording")
    voiced = []
    for a in audios:
        x, sr_f, name, _ = _load_audio(a, sr)
        _check_samples(x, sr_f, name)
        sound = _aligned_sound(x, sr_f, (6.0 if p["very_accurate"] else 3.0) / AUTO_FIRST_PASS[0])
        _, f0 = _praat_pitch(sound, AUTO_FIRST_PASS[0], AUTO_FIRST_PASS[1],
                             float(p["auto_time_step"]), p, name)
        voiced.append(f0[f0 > 0])
    v = np.concatenate(voiced)
    if v.size < int(p["auto_min_voiced"]):
        raise FeatureError(f"only {v.size} voiced frames in {len(audios)} recording(s): cannot "
                           "estimate the speaker's pitch range; set pitch_floor/pitch_ceiling")
    q25, q75 = np.percentile(v, [25, 75])
    return float(p["floor_factor"]) * float(q25), float(p["ceiling_factor"]) * float(q75)


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and stop (exclusive) indices of the True runs of a 1-D bool mask."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def detect_active(intensity: np.ndarray, voiced: np.ndarray, *, silence_threshold_db: float,
                  min_pause_s: float, min_utterance_s: float, min_voiced_s: float,
                  noise_floor_percentile: float = 10.0, noise_margin_db: float | None = None,
                  speech_range_db: float = 15.0, rate: float = PROSODY_RATE
                  ) -> tuple[np.ndarray, float]:
    """Active-utterance mask from intensity (dB) and voicing (module docstring, step 5).

    Parameters
    ----------
    intensity : ndarray, shape (n_frames,), dB
    voiced : ndarray, shape (n_frames,), bool
    silence_threshold_db : float
        Loud = above ``q99(intensity) − silence_threshold_db`` ...
    noise_floor_percentile, noise_margin_db, speech_range_db : float
        ... and above ``min(q_pct(intensity) + noise_margin_db, q99 − speech_range_db)`` (the
        noise floor plus a margin, capped 15 dB below the peak; ``noise_margin_db=None``, the
        default here, leaves the peak-relative rule alone; :func:`extract_prosody` passes its
        ``DEFAULT_PARAMS``, 10th percentile + 6 dB).
    min_pause_s, min_utterance_s, min_voiced_s : float, seconds

    Returns
    -------
    active : ndarray, shape (n_frames,), bool
    threshold_db : float
        The absolute intensity threshold used.
    """
    intensity = np.asarray(intensity, dtype=np.float64)
    voiced = np.asarray(voiced, dtype=bool)
    ref, floor = (float(v) for v in np.percentile(intensity, [99, noise_floor_percentile]))
    thr = ref - float(silence_threshold_db)
    if noise_margin_db is not None:
        thr = max(thr, min(floor + float(noise_margin_db), ref - float(speech_range_db)))
    loud = intensity > thr
    if ref <= INTENSITY_FLOOR_DB:
        return np.zeros(intensity.shape, bool), thr
    starts, stops = _runs(loud)
    # close short pauses between loud runs
    if starts.size > 1:
        gaps = starts[1:] - stops[:-1]
        close = gaps < min_pause_s * rate - 1e-9
        for s, e in zip(stops[:-1][close], starts[1:][close]):
            loud[s:e] = True
        starts, stops = _runs(loud)
    active = np.zeros_like(loud)
    cum_v = np.concatenate([[0], np.cumsum(voiced)])
    for s, e in zip(starts, stops):
        if (e - s) < min_utterance_s * rate - 1e-9:
            continue
        if cum_v[e] - cum_v[s] < min_voiced_s * rate - 1e-9 or cum_v[e] == cum_v[s]:
            continue
        active[s:e] = True
    return active, thr


def intervals_from_mask(mask: np.ndarray, rate: float = PROSODY_RATE,
                        duration: float | None = None) -> np.ndarray:
    """``[start_s, stop_s)`` of each True run; frame k covers ``[(k − ½)/rate, (k + ½)/rate)``.

    Returns
    -------
    ndarray, shape (n_runs, 2), seconds, clipped to ``[0, duration]``.
    """
    s, e = _runs(mask)
    out = np.stack([(s - 0.5) / rate, (e - 0.5) / rate], axis=1).astype(np.float64)
    out = np.clip(out, 0.0, duration if duration is not None else np.inf)
    return out.reshape(-1, 2)


def _standardise(x: np.ndarray, active: np.ndarray, name: str, what: str
                 ) -> tuple[np.ndarray, float, float]:
    mu = float(np.mean(x[active]))
    sd = float(np.std(x[active]))
    if not sd > 1e-12 * (1.0 + abs(mu)):
        warnings.warn(f"{what} is constant over the active speech of {name}: left unscaled "
                      "(zeros)", AnalysisWarning, stacklevel=3)
        sd = 1.0
    return (x - mu) / sd, mu, sd


# --------------------------------------------------------------------------------------------
# entry point


def extract_prosody(audio: Any, sr: float | None = None, rng: np.random.Generator | None = None,
                    **params: Any) -> ProsodyFeatures:
    """Prosody features f^p = [P, ΔP, I] at 100 Hz (§2.2); see the module docstring for the steps.

    Parameters
    ----------
    audio : str, Path or ndarray, shape (n_samples,)
        A wav path (read with :func:`analysis.corpus.io.read_wav` at 16 kHz, mono) or samples
        (float full scale ±1, or integers, scaled by their dtype's full scale).
    sr : float, optional
        Sampling rate in Hz; required with an array.
    rng : numpy.random.Generator, optional
        Source of the N(0, 1) gap fill, the only randomness. Default ``default_rng(0)``, so that
        a call without ``rng`` is reproducible too.
    **params
        Any key of :data:`DEFAULT_PARAMS` (pitch range, Praat settings, activity thresholds,
        low-pass, units).

    Returns
    -------
    ProsodyFeatures
        ``n_frames = floor(duration / 10 ms)``; frame k centred at k·10 ms.

    Raises
    ------
    AudioError
        Missing, unreadable, empty, non-finite or too-short audio (message names the file).
    FeatureError
        Bad parameters (floor ≥ ceiling, unknown names, ...) or no active speech.

    Warns
    -----
    AnalysisWarning
        Clipped audio; constant features; automatic pitch range fallback.
    """
    p = _resolve_params(params)
    x, sr_f, name, notes = _load_audio(audio, sr)
    _check_samples(x, sr_f, name)
    if rng is None:
        rng = np.random.default_rng(0)
    elif not isinstance(rng, np.random.Generator):
        raise FeatureError(f"rng={rng!r} must be a numpy.random.Generator "
                           "(np.random.default_rng(seed))")
    n = n_frames_for(x.size, sr_f)
    if n < 1:  # pragma: no cover - guaranteed by the window-length check
        raise AudioError(f"audio {name} is shorter than one 10 ms frame")
    idb = intensity_db(x, sr_f, n)
    if float(idb.max()) <= INTENSITY_FLOOR_DB:
        raise FeatureError(f"no active speech found in {name}: the signal is digitally silent; "
                           "check the silence threshold and the file")

    # pitch range and pitch
    fl, ce = p["pitch_floor"], p["pitch_ceiling"]
    periods = 6.0 if p["very_accurate"] else 3.0
    auto = fl == "auto" or ce == "auto"
    first_floor = min(AUTO_FIRST_PASS[0], fl) if auto and not isinstance(fl, str) else (
        AUTO_FIRST_PASS[0] if auto else fl)
    sound = _aligned_sound(x, sr_f, periods / first_floor)
    auto_info: dict[str, Any] = {}
    if auto:
        afl, ace, auto_info = auto_pitch_range(sound, p, name)
        fl = afl if fl == "auto" else fl
        ce = ace if ce == "auto" else ce
        if fl >= ce:
            raise FeatureError(f"pitch_floor={fl:.1f} Hz ≥ pitch_ceiling={ce:.1f} Hz for {name} "
                               "after the automatic estimate: set both explicitly")
    nyq = sr_f / 2
    if ce >= nyq:
        raise FeatureError(f"pitch_ceiling={ce:.1f} Hz is not below the Nyquist frequency "
                           f"{nyq:.0f} Hz of {name}: lower it")
    if periods / fl != periods / first_floor:
        sound = _aligned_sound(x, sr_f, periods / fl)
    xs, f0 = _praat_pitch(sound, fl, ce, HOP_S, p, name)
    grid = np.arange(n) * HOP_S
    pitch_hz = _sample_pitch_on_grid(xs, f0, grid)
    voiced = ~np.isnan(pitch_hz)
    align_err = _grid_offset(xs, grid)

    active, thr = detect_active(idb, voiced, silence_threshold_db=p["silence_threshold_db"],
                                min_pause_s=p["min_pause_s"], min_utterance_s=p["min_utterance_s"],
                                min_voiced_s=p["min_voiced_s"],
                                noise_floor_percentile=p["noise_floor_percentile"],
                                noise_margin_db=p["noise_margin_db"],
                                speech_range_db=p["speech_range_db"])
    if not active.any():
        raise FeatureError(
            f"no active speech found in {name}: check the silence threshold "
            f"(silence_threshold_db={p['silence_threshold_db']}, {int(voiced.sum())} voiced "
            "frames) and min_utterance_s/min_voiced_s")

    # P: interpolate inside utterances, remove mean, low-pass per utterance; ΔP per utterance
    pv = pitch_hz if p["pitch_unit"] == "hz" else 12.0 * np.log2(pitch_hz / 100.0)
    starts, stops = _runs(active)
    contour = np.zeros(n)
    for s, e in zip(starts, stops):
        seg = pv[s:e]
        ok = ~np.isnan(seg)
        idx = np.flatnonzero(ok)
        contour[s:e] = np.interp(np.arange(e - s), idx, seg[idx])
    contour[active] -= contour[active].mean()
    contour[~active] = 0.0
    if p["lowpass_hz"] is not None:
        h, gain, n_sections = butter_lowpass_response(p["lowpass_order"], p["lowpass_hz"],
                                                      PROSODY_RATE)
        # scipy.signal.sosfiltfilt's default padlen (an odd order's first-order section counts less)
        default_pad = 3 * (2 * n_sections + 1 - p["lowpass_order"] % 2)
        for s, e in zip(starts, stops):
            if e - s >= 3:
                contour[s:e] = zero_phase_lowpass(contour[s:e], h, gain,
                                                  padlen=min(default_pad, e - s - 1))
    dpitch = np.zeros(n)
    for s, e in zip(starts, stops):
        if e - s >= 2:
            dpitch[s:e] = np.gradient(contour[s:e])

    inten = idb if p["intensity_scale"] == "db" else 10.0 ** (idb / 10.0)
    P, pm, ps = _standardise(contour, active, name, "the pitch contour P")
    dP, dm, ds = _standardise(dpitch, active, name, "the pitch derivative ΔP")
    I, im, isd = _standardise(inten, active, name, "the intensity I")
    feats = np.stack([P, dP, I], axis=1)
    gap = ~active
    feats[gap] = rng.standard_normal((int(gap.sum()), 3))

    used = dict(p)
    used.update({
        "pitch_floor": float(fl), "pitch_ceiling": float(ce),
        "pitch_floor_requested": params.get("pitch_floor", DEFAULT_PARAMS["pitch_floor"]),
        "pitch_ceiling_requested": params.get("pitch_ceiling", DEFAULT_PARAMS["pitch_ceiling"]),
        **auto_info,
        "intensity_threshold_db": float(thr), "rate": PROSODY_RATE,
        "intensity_window_s": INTENSITY_WINDOW_S, "kaiser_beta": KAISER_BETA,
        "kaiser_taps": int(kaiser_window(sr_f).size),
        "sr": sr_f, "n_samples": int(x.size), "duration_s": x.size / sr_f, "source": name,
        "read_notes": notes, "praat_grid_offset_s": align_err,
        "normalisation": {"P": [pm, ps], "dP": [dm, ds], "I": [im, isd]},
    })
    return ProsodyFeatures(features=feats, rate=PROSODY_RATE, active=active, pitch_hz=pitch_hz,
                           intensity_db=idb, params=used,
                           utterances=intervals_from_mask(active, PROSODY_RATE, x.size / sr_f))


# --------------------------------------------------------------------------------------------
# rate conversion


def to_gesture_rate(x: np.ndarray, n_frames: int | None = None, src_rate: float = PROSODY_RATE,
                    dst_rate: float = 30.0, kind: str = "labels") -> np.ndarray:
    """Resample a 100 Hz label or feature stream to the gesture rate (30 fps, §3.1).

    Parameters
    ----------
    x : ndarray, shape (n_src,) or (n_src, d)
        Stream at ``src_rate``, frame k at ``k / src_rate``.
    n_frames : int, optional
        Output length (e.g. the pose frame count); default ``floor(n_src · dst / src)``.
        Instants past the end of ``x`` take its last frame.
    kind : {"labels", "features"}
        ``"labels"``: the value of the source frame nearest to each instant ``k / dst_rate``
        (index ``floor(k · src/dst + ½)``, ties to the later frame; no averaging, labels stay
        labels, dtype kept). ``"features"``: linear interpolation (float64).

    Returns
    -------
    ndarray, shape (n_frames,) or (n_frames, d)

    Examples
    --------
    >>> to_gesture_rate(np.arange(10), kind="labels")
    array([0, 3, 7])
    """
    x = np.asarray(x)
    if x.ndim not in (1, 2) or x.shape[0] == 0:
        raise FeatureError(f"stream of shape {x.shape}: pass a non-empty (n,) or (n, d) array")
    if not (_is_pos(src_rate) and _is_pos(dst_rate)):
        raise FeatureError(f"src_rate={src_rate!r} and dst_rate={dst_rate!r} must be positive Hz")
    if kind not in ("labels", "features"):
        raise FeatureError(f"kind={kind!r}: use 'labels' or 'features'")
    n_src = x.shape[0]
    if n_frames is None:
        n_frames = int(math.floor(n_src * dst_rate / src_rate + 1e-9))
    if not (isinstance(n_frames, (int, np.integer)) and n_frames >= 0):
        raise FeatureError(f"n_frames={n_frames!r} must be an integer ≥ 0")
    pos = np.arange(n_frames) * (float(src_rate) / float(dst_rate))
    if kind == "labels":
        idx = np.minimum(np.floor(pos + 0.5 + 1e-9).astype(np.int64), n_src - 1)
        return x[idx]
    xf = x.astype(np.float64)
    src_pos = np.arange(n_src)
    if xf.ndim == 1:
        return np.interp(pos, src_pos, xf)
    return np.stack([np.interp(pos, src_pos, xf[:, j]) for j in range(xf.shape[1])], axis=1)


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
        "params": json.loads(json.dumps(pf.params, default=_jsonable)),
    }
