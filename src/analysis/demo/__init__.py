"""The demo speaker: a virtual speaker with planted prosody–gesture structure.

The paper's corpus (§5: one speaker, four ~7 min stories, stereo video at 30 fps, 16 kHz
audio) is private, so the project ships a generator for a synthetic speaker whose
prosody–gesture relation is *known*. Every later stage can then be scored against the truth:
Stage I (§3.1) must recover the planted gesture and prosody patterns, Stage II (§3.2) the
planted joint patterns, and synthesis (§4) should reproduce the gesture that goes with a
prosody pattern.

The planted structure
---------------------
A hidden sequence of the six :data:`JOINT_PATTERNS` is drawn from a first-order Markov chain
(:data:`JOINT_TRANSITIONS`, no self transitions, uniform start). Each joint pattern is one or
two *sub-units*, each pairing one of the five :data:`PROSODY_PATTERNS` with one of the five
:data:`GESTURE_PATTERNS`:

=====  ================  ===========================================  ===========
index  name              sub-units (prosody + gesture)                length (s)
=====  ================  ===========================================  ===========
0      question          rising + tilt                                0.8–1.8
1      statement         falling + nod                                0.7–1.6
2      negation          rise-fall + shake                            0.9–1.9
3      continuation      high-flat + drift                            1.0–2.2
4      pause             low-flat (voiced, then silence) + still      0.7–1.6
5      hesitant-denial   high-flat + still, then falling + shake      0.55–0.9,
                                                                      then 0.7–1.3
=====  ================  ===========================================  ===========

So the relation is learnable but not a lookup table: ``falling`` goes with ``nod`` (1) or,
when it follows a ``high-flat`` hesitation, with ``shake`` (5); ``high-flat`` goes with
``drift`` (3) or ``still`` (5); ``shake`` and ``still`` each occur in two joint patterns.
The chain never goes 3 → 1 (``continuation`` → ``statement``), so "high-flat then falling"
always means pattern 5 and prosody context alone disambiguates the gesture. Pattern 5 is a
*label pair transition* inside one joint pattern, which is what the 4-state branches of
Γ_gp (§3.2) are there to model.

Gestures (30 fps, degrees, [pitch, yaw, roll] = rotations about x, y, z; positive pitch =
chin down). Every gesture starts and ends at the neutral pose (0, 0, 0):

* ``nod``: pitch ``A·sin(π u)``, A = 8°: one chin-down-and-back movement;
* ``shake``: yaw ``A·sin(4π u)·sin(π u)``, A = 11° (peaks ≈ 10°), two cycles, always
  starting towards positive yaw;
* ``tilt``: roll ``A·sin(π u)^0.7`` (quick excursion, hold, return), A = 7°;
* ``drift``: slow excursion ``yaw = 7°·sin(π u)``, ``pitch = −4.5°·sin(π u)`` (head up and
  aside);
* ``still``: neutral.

Each gesture has **one shape whatever its length** (only its speed and amplitude vary): a
left-to-right branch of N states models one shape, so a gesture whose number of cycles grew
with its length would be two patterns to Stage I. (Generator v2 had 1–2 nods and 2–3 shake
cycles and a drift of 4°: EM then preferred splitting shake and merging drift with still,
with a higher likelihood than the planted labelling — frame agreement ≈ 0.72 on 3 × 60 s.)

Here ``u ∈ [0, 1)`` is the position within the gesture segment after a monotone time warp
``u + w sin(2πu)/(2π)``, ``w ~ U(−0.2, 0.2)`` (speed ±20 %); amplitudes are scaled by
``U(0.75, 1.25)`` (±25 %) per segment, and white N(0, 0.3°²) noise is added to every angle
of every frame. Gesture boundaries lead or lag the prosody boundaries by ``U(−100, 100)`` ms
each (never closer than :data:`MIN_GESTURE_S` to the next boundary).

Prosody (F0 in Hz, speaker range 90–220 Hz, each contour scaled by ``U(0.93, 1.07)`` per
segment): ``rising`` 115 → 195 (``u^1.5``), ``falling`` 175 → 100, ``rise-fall`` 120 → peak
≈ 200 at mid → 110, ``high-flat`` 180 → 172, ``low-flat`` ≈ 98 Hz for the first 30–45 % of the
segment, then a pause (no voicing, only the noise floor). Joins between segments are smoothed
over 50 ms.

Audio (16 kHz, 16-bit mono) comes from a source-filter model: a Rosenberg glottal pulse
train following the F0 contour (differentiated for lip radiation, 0.6 % jitter, 4 %
shimmer per period, a little aspiration noise), syllables of 0.18–0.27 s (≈ 4.4 Hz) each with
its own vowel (5 vowels, formants of an adult male speaker, 3 cascaded resonators with
targets smoothed over 25 ms) and a raised-sine intensity envelope that never drops below
35 % inside an utterance (so that the whole utterance stays voiced for a pitch tracker), and
a constant white noise floor 60 dB below the speech RMS level (the only thing left in
pauses). Speech is scaled to an RMS of 0.1 full scale over voiced samples.

Separability (measured on seed 0, 3 × 60 s train + 1 × 60 s test)
-----------------------------------------------------------------
A 5-branch × 10-state diagonal-Gaussian parallel HMM on ``[angles, Δangles]`` whose states
are fitted to the planted segments recovers the planted gestures with 0.98–0.99 frame
agreement (``tests/test_demo.py`` checks ≥ 0.95); EM (hmmlearn) started there stays at 0.98
and reaches a far higher likelihood than EM from random 1 s chunks (three such restarts gave
0.59–0.87 agreement): the planted patterns are the likelihood optimum, but Stage I needs a
careful initialisation or enough restarts to find them.

Files
-----
``<root>/manifest.yaml`` (the format of ``data_manifests/README.md``, every file with its
sha256), ``audio/<id>.wav``, ``pose/<id>.csv`` (not for the synth recording) and
``labels/<id>.npz`` with

* ``gesture``, ``prosody``, ``joint`` : int64, shape (n_frames,) — pattern index (into
  :data:`GESTURE_PATTERNS`, :data:`PROSODY_PATTERNS`, :data:`JOINT_PATTERNS`) of video frame
  ``k`` at time ``k / 30`` s. ``gesture`` follows the gesture timeline, ``prosody`` and
  ``joint`` the prosody (speech) timeline.
* ``f0_hz`` : float64, shape (n_f0,) — planted F0 at time ``i / 100`` s, 0 where unvoiced.
* ``segments`` : int64, shape (L, 3) — ``[start_frame, stop_frame, joint_id]`` of each joint
  pattern on the prosody timeline (``stop`` exclusive); they tile ``0 .. n_frames``.

Recordings ``story1 .. story{n_train}`` are ``train``, the next ``n_test`` are ``test`` (the
paper's 3 + 1 by default), and ``synth1`` (audio only, same length) is new speech for the
synthesis path. Each recording has its own random stream ``default_rng([seed, index])``.
"""

from __future__ import annotations

import hashlib
import io as _io
import math
import os
import shutil
import tempfile
import warnings
import wave
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import yaml

from analysis.core import config
from analysis.core.errors import AnalysisWarning, ManifestError, ParameterError

__all__ = [
    "SMOKE_DURATION_S", "DEFAULT_DURATION_S", "GESTURE_PATTERNS", "PROSODY_PATTERNS",
    "JointPattern", "JOINT_PATTERNS", "JOINT_TRANSITIONS", "GENERATOR_VERSION",
    "AUDIO_SR", "POSE_FPS", "F0_RATE_HZ", "MIN_GESTURE_S", "MANIFEST_NAME",
    "build_demo_stereo", "stereo_cameras", "STEREO_BASELINE_M", "STEREO_SIZE",
    "build_demo_corpus", "resolve_manifest", "generate_recording", "default_root",
]

#: Length of each demo recording in smoke mode (tests, ``smoke=True`` notebooks), seconds.
SMOKE_DURATION_S = 10.0
#: Default length of each demo recording, seconds.
DEFAULT_DURATION_S = 60.0
#: Bumped whenever the generator's output changes; recorded in the manifest description.
GENERATOR_VERSION = 3

#: Audio sample rate (Hz), video frame rate (fps) and rate of the planted F0 track (Hz).
AUDIO_SR = 16000
POSE_FPS = 30.0
F0_RATE_HZ = 100.0
#: Shortest gesture segment (s): the paper's N = 10 states at 30 fps (§3.1).
MIN_GESTURE_S = 1.0 / 3.0
#: File name of the manifest inside a demo corpus folder.
MANIFEST_NAME = "manifest.yaml"

#: Head-gesture patterns; index = the planted ``gesture`` label.
GESTURE_PATTERNS = ("nod", "shake", "tilt", "drift", "still")
#: Prosody patterns; index = the planted ``prosody`` label.
PROSODY_PATTERNS = ("rising", "falling", "rise-fall", "high-flat", "low-flat")


@dataclass(frozen=True)
class JointPattern:
    """One planted joint prosody–gesture pattern.

    Attributes
    ----------
    name : str
    units : tuple of (prosody, gesture) name pairs
        The sub-units, in order (one or two).
    durations_s : tuple of (low, high)
        Uniform duration range of each sub-unit, seconds.
    description : str
        What the pattern stands for and why it is there.
    """

    name: str
    units: tuple[tuple[str, str], ...]
    durations_s: tuple[tuple[float, float], ...]
    description: str


#: The six planted joint patterns; index = the planted ``joint`` label.
JOINT_PATTERNS = (
    JointPattern("question", (("rising", "tilt"),), ((0.8, 1.8),),
                 "rising F0 with a head tilt (roll excursion and return)"),
    JointPattern("statement", (("falling", "nod"),), ((0.7, 1.6),),
                 "falling F0 with a nod; 'falling' also occurs in hesitant-denial, with a shake"),
    JointPattern("negation", (("rise-fall", "shake"),), ((0.9, 1.9),),
                 "rise-fall F0 with a head shake"),
    JointPattern("continuation", (("high-flat", "drift"),), ((1.0, 2.2),),
                 "high level F0 with a slow small drift in yaw and pitch; never followed by "
                 "'statement', so high-flat → falling always means hesitant-denial"),
    JointPattern("pause", (("low-flat", "still"),), ((0.7, 1.6),),
                 "a short low level stretch, then a real pause (silence + noise floor); head still"),
    JointPattern("hesitant-denial", (("high-flat", "still"), ("falling", "shake")),
                 ((0.55, 0.9), (0.7, 1.3)),
                 "two sub-units: a high-flat hesitation with the head still, then falling F0 "
                 "with a shake (a label pair transition inside one pattern, cf. Γ_gp §3.2)"),
)

#: Markov chain over :data:`JOINT_PATTERNS` (row = from, column = to); rows sum to 1.
JOINT_TRANSITIONS = np.array([
    # que   sta   neg   con   pau   hes
    [0.00, 0.35, 0.15, 0.15, 0.35, 0.00],   # question
    [0.20, 0.00, 0.15, 0.25, 0.40, 0.00],   # statement
    [0.00, 0.30, 0.00, 0.15, 0.25, 0.30],   # negation
    [0.40, 0.00, 0.30, 0.00, 0.30, 0.00],   # continuation
    [0.20, 0.30, 0.10, 0.20, 0.00, 0.20],   # pause
    [0.25, 0.00, 0.00, 0.25, 0.50, 0.00],   # hesitant-denial
])
JOINT_TRANSITIONS.setflags(write=False)

# gesture amplitudes (degrees) and prosody contours (Hz) at nominal scale
_NOD_DEG, _SHAKE_DEG, _TILT_DEG = 8.0, 11.0, 7.0
_DRIFT_YAW_DEG, _DRIFT_PITCH_DEG = 7.0, -4.5
_POSE_NOISE_DEG = 0.3
_AMP_RANGE = (0.75, 1.25)
_WARP_MAX = 0.2
_LAG_MAX_S = 0.1
_F0_SCALE_RANGE = (0.93, 1.07)
_F0_LIMITS_HZ = (90.0, 220.0)
_LOWFLAT_VOICED = (0.30, 0.45)
_SYLLABLE_S = (0.18, 0.27)
_ENV_FLOOR = 0.35
_SPEECH_RMS = 0.1
_NOISE_FLOOR_DB = -60.0
_JITTER, _SHIMMER, _ASPIRATION = 0.006, 0.04, 0.02
#: (F1, F2, F3) Hz of /a e i o u/, adult male (Peterson & Barney 1952), and bandwidths.
_VOWELS_HZ = np.array([[730, 1090, 2440], [530, 1840, 2480], [270, 2290, 3010],
                       [570, 840, 2410], [300, 870, 2240]], dtype=np.float64)
_BANDWIDTHS_HZ = np.array([80.0, 100.0, 140.0])


# ---------------------------------------------------------------------------------------------
# the hidden joint-pattern sequence
# ---------------------------------------------------------------------------------------------

def _unit_durations(pattern: JointPattern, rng: np.random.Generator) -> list[float]:
    return [float(rng.uniform(lo, hi)) for lo, hi in pattern.durations_s]


def _draw_sequence(duration_s: float, rng: np.random.Generator) -> list[tuple[int, list[float]]]:
    """Joint patterns with sub-unit durations that add up to exactly ``duration_s``.

    Patterns are drawn until they cover ``duration_s``. The last one is shortened to fit when
    what is left is at least its shortest allowed length; otherwise it is dropped and all
    durations are stretched uniformly (so no sub-unit is ever shorter than its range allows).
    """
    seq: list[tuple[int, list[float]]] = []
    total = 0.0
    j = int(rng.integers(len(JOINT_PATTERNS)))
    while True:
        pat = JOINT_PATTERNS[j]
        durs = _unit_durations(pat, rng)
        need = duration_s - total
        if sum(durs) >= need:
            shortest = sum(lo for lo, _ in pat.durations_s)
            if need >= shortest:
                scale = need / sum(durs)
                seq.append((j, [d * scale for d in durs]))
            elif seq:
                stretch = duration_s / total
                seq = [(jj, [d * stretch for d in dd]) for jj, dd in seq]
            else:  # duration shorter than one pattern: cannot happen for duration >= 3 s
                seq.append((j, [d * duration_s / sum(durs) for d in durs]))
            break
        seq.append((j, durs))
        total += sum(durs)
        j = int(rng.choice(len(JOINT_PATTERNS), p=JOINT_TRANSITIONS[j]))
    return seq


@dataclass
class _Timeline:
    bounds: np.ndarray      # (S + 1,) prosody sub-unit boundaries, s
    gbounds: np.ndarray     # (S + 1,) gesture sub-unit boundaries, s
    prosody: np.ndarray     # (S,) prosody pattern index
    gesture: np.ndarray     # (S,) gesture pattern index
    joint: np.ndarray       # (S,) joint pattern index of the sub-unit
    unit_start: np.ndarray  # (L + 1,) indices into bounds where joint patterns start (+ end)


def _timeline(duration_s: float, rng: np.random.Generator, lag_s: float = 0.0) -> _Timeline:
    seq = _draw_sequence(duration_s, rng)
    pros, gest, joint, durs, starts = [], [], [], [], []
    for j, dd in seq:
        starts.append(len(durs))
        for (p, g), d in zip(JOINT_PATTERNS[j].units, dd):
            pros.append(PROSODY_PATTERNS.index(p))
            gest.append(GESTURE_PATTERNS.index(g))
            joint.append(j)
            durs.append(d)
    starts.append(len(durs))
    bounds = np.concatenate([[0.0], np.cumsum(durs)])
    bounds[-1] = duration_s
    gb = bounds.copy()
    lags = rng.uniform(-_LAG_MAX_S, _LAG_MAX_S, size=len(bounds))
    gb[1:-1] += lags[1:-1] + lag_s            # lag_s: gestures follow prosody (issue 11)
    for i in range(1, len(gb) - 1):             # keep every gesture >= MIN_GESTURE_S
        gb[i] = max(gb[i], gb[i - 1] + MIN_GESTURE_S)
    for i in range(len(gb) - 2, 0, -1):
        gb[i] = min(gb[i], gb[i + 1] - MIN_GESTURE_S)
    return _Timeline(bounds, gb, np.array(pros), np.array(gest), np.array(joint),
                     np.array(starts))


# ---------------------------------------------------------------------------------------------
# head pose
# ---------------------------------------------------------------------------------------------

def _gesture_shape(g: int, u: np.ndarray) -> np.ndarray:
    """Nominal angles (len(u), 3) of gesture ``g`` at warped positions ``u`` in [0, 1)."""
    out = np.zeros((u.size, 3))
    name = GESTURE_PATTERNS[g]
    if name == "nod":
        out[:, 0] = _NOD_DEG * np.sin(np.pi * u)
    elif name == "shake":
        out[:, 1] = _SHAKE_DEG * np.sin(4 * np.pi * u) * np.sin(np.pi * u)
    elif name == "tilt":
        out[:, 2] = _TILT_DEG * np.sin(np.pi * u) ** 0.7
    elif name == "drift":
        hump = np.sin(np.pi * u)
        out[:, 0] = _DRIFT_PITCH_DEG * hump
        out[:, 1] = _DRIFT_YAW_DEG * hump
    return out


def _pose(tl: _Timeline, n_frames: int, rng: np.random.Generator) -> np.ndarray:
    t = np.arange(n_frames) / POSE_FPS
    angles = np.zeros((n_frames, 3))
    for i, g in enumerate(tl.gesture):
        a, b = tl.gbounds[i], tl.gbounds[i + 1]
        k = slice(np.searchsorted(t, a, "left"), np.searchsorted(t, b, "left"))
        amp = rng.uniform(*_AMP_RANGE)
        w = rng.uniform(-_WARP_MAX, _WARP_MAX)
        u = (t[k] - a) / (b - a)
        u = np.clip(u + w * np.sin(2 * np.pi * u) / (2 * np.pi), 0.0, 1.0)
        angles[k] = amp * _gesture_shape(int(g), u)
    angles += rng.normal(0.0, _POSE_NOISE_DEG, size=angles.shape)
    return angles


def _frame_labels(bounds: np.ndarray, values: np.ndarray, times: np.ndarray) -> np.ndarray:
    idx = np.clip(np.searchsorted(bounds, times, "right") - 1, 0, len(values) - 1)
    return np.asarray(values, dtype=np.int64)[idx]


# ---------------------------------------------------------------------------------------------
# F0 and audio
# ---------------------------------------------------------------------------------------------

def _f0_track(tl: _Timeline, times: np.ndarray, scale: np.ndarray, vfrac: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Nominal F0 (Hz) and voicing at ``times`` (s); ``scale``, ``vfrac`` per sub-unit."""
    S = len(tl.prosody)
    seg = np.clip(np.searchsorted(tl.bounds, times, "right") - 1, 0, S - 1)
    a, b = tl.bounds[seg], tl.bounds[seg + 1]
    u = np.clip((times - a) / (b - a), 0.0, 1.0)
    p = tl.prosody[seg]
    names = np.array(PROSODY_PATTERNS)[p]
    f0 = np.empty_like(times)
    f0[names == "rising"] = (115 + 80 * u ** 1.5)[names == "rising"]
    f0[names == "falling"] = (175 - 75 * u)[names == "falling"]
    rf = 120 - 10 * u + 80 * np.sin(np.pi * u) ** 1.5
    f0[names == "rise-fall"] = rf[names == "rise-fall"]
    f0[names == "high-flat"] = (180 - 8 * u)[names == "high-flat"]
    low = names == "low-flat"
    f0[low] = (98 - 4 * u)[low]
    voiced = ~low | (u < vfrac[seg])
    f0 = np.clip(f0 * scale[seg], *_F0_LIMITS_HZ)
    return f0, voiced


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average over ``width`` samples (edges average what is available)."""
    if width <= 1:
        return np.array(x, dtype=np.float64)
    c = np.concatenate([[0.0], np.cumsum(x, dtype=np.float64)])
    n = x.size
    lo = np.clip(np.arange(n) - width // 2, 0, n)
    hi = np.clip(np.arange(n) - width // 2 + width, 0, n)
    return (c[hi] - c[lo]) / (hi - lo)


@lru_cache(maxsize=1)
def _resonator_kernel():
    import numba

    @numba.njit(cache=True)
    def cascade(x, a1, a2, b0):  # pragma: no cover - compiled
        y = x.copy()
        n_res, n = a1.shape
        for r in range(n_res):
            y1 = 0.0
            y2 = 0.0
            for i in range(n):
                v = b0[r, i] * y[i] + a1[r, i] * y1 + a2[r, i] * y2
                y2 = y1
                y1 = v
                y[i] = v
        return y

    return cascade


def _formant_filter(x: np.ndarray, formants: np.ndarray) -> np.ndarray:
    """Cascade of 2nd-order resonators (unity DC gain), per-sample formants (3, n) in Hz."""
    r = np.exp(-np.pi * _BANDWIDTHS_HZ[:, None] / AUDIO_SR)
    a1 = 2 * r * np.cos(2 * np.pi * formants / AUDIO_SR)
    a2 = np.broadcast_to(-r ** 2, formants.shape)
    b0 = 1.0 - a1 - a2
    return _resonator_kernel()(np.ascontiguousarray(x), np.ascontiguousarray(a1),
                               np.ascontiguousarray(a2), np.ascontiguousarray(b0))


def _audio(tl: _Timeline, n_samples: int, f0_frames: np.ndarray, vfrac: np.ndarray,
           rng: np.random.Generator) -> np.ndarray:
    sr = AUDIO_SR
    ts = np.arange(n_samples) / sr
    tf = np.arange(f0_frames.size) / F0_RATE_HZ
    f0 = np.interp(ts, tf, f0_frames)
    _, voiced = _f0_track(tl, ts, np.ones(len(tl.prosody)), vfrac)  # voicing; F0 from frames
    gate = _smooth(voiced.astype(np.float64), int(0.01 * sr))
    # source: Rosenberg pulses with jitter (smooth per-period F0 noise) and shimmer
    jit = _smooth(rng.normal(size=n_samples), int(0.004 * sr))
    jit *= _JITTER / max(jit.std(), 1e-12)
    phase = np.cumsum(f0 * (1.0 + jit) / sr)
    period = np.floor(phase).astype(np.int64)
    frac = phase - period
    tp, tn = 0.40, 0.16
    pulse = np.where(frac < tp, 0.5 * (1 - np.cos(np.pi * frac / tp)),
                     np.where(frac < tp + tn, np.cos(np.pi * (frac - tp) / (2 * tn)), 0.0))
    shimmer = 1.0 + _SHIMMER * rng.normal(size=period[-1] + 2)
    pulse *= shimmer[period]
    source = np.diff(pulse, prepend=0.0) * (f0 / 120.0)  # lip radiation; keep level ~F0-flat
    source += _ASPIRATION * pulse.std() * rng.normal(size=n_samples) * pulse
    # syllables: vowel per syllable, raised-sine envelope with a floor inside utterances
    syl_b = [0.0]
    while syl_b[-1] < ts[-1] + 1.0 / sr:
        syl_b.append(syl_b[-1] + rng.uniform(*_SYLLABLE_S))
    syl_b = np.asarray(syl_b)
    vowels = rng.integers(len(_VOWELS_HZ), size=syl_b.size)
    stress = rng.uniform(0.8, 1.2, size=syl_b.size)
    si = np.clip(np.searchsorted(syl_b, ts, "right") - 1, 0, syl_b.size - 2)
    v = (ts - syl_b[si]) / (syl_b[si + 1] - syl_b[si])
    env = stress[si] * (_ENV_FLOOR + (1 - _ENV_FLOOR) * np.sin(np.pi * v) ** 2)
    env *= np.sqrt(f0 / 140.0)               # louder when higher, as speakers tend to be
    formants = np.stack([_smooth(_VOWELS_HZ[vowels[si], k], int(0.025 * sr)) for k in range(3)])
    speech = _formant_filter(source * env, formants) * gate
    rms = math.sqrt(float(np.mean(speech[voiced] ** 2))) if voiced.any() else 1.0
    speech *= _SPEECH_RMS / rms
    noise = _SPEECH_RMS * 10 ** (_NOISE_FLOOR_DB / 20) * rng.normal(size=n_samples)
    return np.clip(speech + noise, -0.999, 0.999)


# ---------------------------------------------------------------------------------------------
# one recording
# ---------------------------------------------------------------------------------------------

def generate_recording(duration_s: float, rng: np.random.Generator,
                       gesture_lag_frames: int = 0) -> dict[str, np.ndarray]:
    """Generate one demo recording in memory.

    Parameters
    ----------
    duration_s : float
        Length, seconds (>= 3).
    rng : numpy.random.Generator
        The only source of randomness.
    gesture_lag_frames : int
        Planted lag (issue 11): every inner gesture boundary is moved ``gesture_lag_frames / 30``
        s later than the prosody boundary it goes with (before the ±100 ms jitter is clamped to
        the minimum gesture length), so gestures follow their prosody pattern by that many frames
        (negative: precede it). The first gesture is longer and the last shorter by the lag. 0
        (default) draws exactly the same random numbers and gives the same recording as before.

    Returns
    -------
    dict
        ``audio`` (n_samples,) float64 in [-1, 1] at :data:`AUDIO_SR`; ``angles``
        (n_frames, 3) degrees [pitch, yaw, roll] at :data:`POSE_FPS`; and the label arrays
        ``gesture``, ``prosody``, ``joint`` (n_frames,), ``f0_hz`` (n_f0,) at
        :data:`F0_RATE_HZ`, ``segments`` (L, 3) as described in the module docstring.
        ``n_samples = round(duration_s·16000)``, ``n_frames = round(duration_s·30)``,
        ``n_f0 = round(duration_s·100)``.
    """
    _check_duration(duration_s)
    lag = _check_lag(gesture_lag_frames)
    tl = _timeline(float(duration_s), rng, lag / POSE_FPS)
    n_frames = int(round(duration_s * POSE_FPS))
    n_f0 = int(round(duration_s * F0_RATE_HZ))
    n_samples = int(round(duration_s * AUDIO_SR))
    tframe = np.arange(n_frames) / POSE_FPS
    angles = _pose(tl, n_frames, rng)
    tf0 = np.arange(n_f0) / F0_RATE_HZ
    scale = rng.uniform(*_F0_SCALE_RANGE, size=len(tl.prosody))
    vfrac = rng.uniform(*_LOWFLAT_VOICED, size=len(tl.prosody))
    f0, voiced = _f0_track(tl, tf0, scale, vfrac)
    # smooth joins over 50 ms inside voiced runs (unvoiced frames hold the nearest value)
    idx = np.where(voiced, np.arange(n_f0), 0)
    np.maximum.accumulate(idx, out=idx)
    held = f0[idx]
    f0 = np.where(voiced, np.exp(_smooth(np.log(held), 5)), 0.0)
    f0_filled = np.where(voiced, f0, held)
    audio = _audio(tl, n_samples, f0_filled, vfrac, rng)
    ustart = tl.bounds[tl.unit_start]
    seg_frames = np.searchsorted(tframe, ustart, "left")
    segments = np.stack([seg_frames[:-1], seg_frames[1:], tl.joint[tl.unit_start[:-1]]],
                        axis=1).astype(np.int64)
    segments[-1, 1] = n_frames
    return {
        "audio": audio,
        "angles": angles,
        "gesture": _frame_labels(tl.gbounds, tl.gesture, tframe),
        "prosody": _frame_labels(tl.bounds, tl.prosody, tframe),
        "joint": _frame_labels(tl.bounds, tl.joint, tframe),
        "f0_hz": f0.astype(np.float64),
        "segments": segments,
    }


# ---------------------------------------------------------------------------------------------
# files
# ---------------------------------------------------------------------------------------------

def _write_wav(path: Path, audio: np.ndarray) -> None:
    pcm = np.round(np.clip(audio, -1.0, 1.0) * 32767.0).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(AUDIO_SR)
        w.writeframes(pcm.tobytes())


def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez``-compatible, but byte-stable: fixed member order and zip timestamps."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, arr in arrays.items():
            buf = _io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arr), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


_LABEL_KEYS = ("gesture", "prosody", "joint", "f0_hz", "segments")


def _write_corpus(folder: Path, seed: int, duration_s: float, n_train: int, n_test: int,
                  gesture_lag_frames: int = 0) -> None:
    from analysis.corpus.io import write_pose_csv

    for sub in ("audio", "pose", "labels"):
        (folder / sub).mkdir()
    ids = [f"story{i + 1}" for i in range(n_train + n_test)] + ["synth1"]
    splits = ["train"] * n_train + ["test"] * n_test + ["synth"]
    records = []
    for i, (rid, split) in enumerate(zip(ids, splits)):
        lag_kw = {"gesture_lag_frames": gesture_lag_frames} if gesture_lag_frames else {}
        rec = generate_recording(duration_s, np.random.default_rng([seed, i]), **lag_kw)
        entry: dict = {"id": rid, "split": split}
        _write_wav(folder / "audio" / f"{rid}.wav", rec["audio"])
        entry["audio"] = {"path": f"audio/{rid}.wav"}
        if split != "synth":
            write_pose_csv(folder / "pose" / f"{rid}.csv", rec["angles"], POSE_FPS)
            entry["pose"] = {"path": f"pose/{rid}.csv", "format": "csv"}
        _write_npz(folder / "labels" / f"{rid}.npz", {k: rec[k] for k in _LABEL_KEYS})
        entry["labels"] = {"path": f"labels/{rid}.npz"}
        for key in ("audio", "pose", "labels"):
            if key in entry:
                entry[key]["sha256"] = _sha256(folder / entry[key]["path"])
        records.append(entry)
    manifest = {
        "name": f"demo-speaker-seed{seed}" + (f"-lag{gesture_lag_frames}" if gesture_lag_frames else ""),
        "description": (
            f"Synthetic demo speaker with planted prosody-gesture structure (generator "
            f"version {GENERATOR_VERSION}, seed {seed}, {duration_s:g} s per recording): "
            "6 joint patterns pairing 5 prosody patterns with 5 head gestures; planted labels "
            "in labels/<id>.npz. See analysis.demo."
            + (f" Gestures follow their prosody pattern by {gesture_lag_frames} frames "
               "(planted lag)." if gesture_lag_frames else "")),
        "license": f"CC0 — synthetic demo speaker generated by analysis.demo (seed {seed})",
        "recordings": records,
    }
    text = yaml.safe_dump(manifest, sort_keys=False, allow_unicode=True, width=100)
    (folder / MANIFEST_NAME).write_text(text, encoding="utf-8")


def _check_complete(folder: Path) -> str | None:
    """``None`` when ``folder`` holds a complete demo corpus, else what is wrong."""
    mpath = folder / MANIFEST_NAME
    if not mpath.is_file():
        return f"{MANIFEST_NAME} is missing"
    try:
        manifest = yaml.safe_load(mpath.read_text(encoding="utf-8"))
        recordings = manifest["recordings"]
        for rec in recordings:
            for key in ("audio", "pose", "labels"):
                if key not in rec:
                    continue
                f = folder / rec[key]["path"]
                if not f.is_file():
                    return f"{rec[key]['path']} is missing"
                if _sha256(f) != rec[key]["sha256"]:
                    return f"{rec[key]['path']} does not match its sha256"
    except (yaml.YAMLError, KeyError, TypeError, UnicodeDecodeError) as exc:
        return f"{MANIFEST_NAME} is unreadable ({type(exc).__name__}: {exc})"
    if f"generator version {GENERATOR_VERSION}," not in str(manifest.get("description", "")):
        warnings.warn(f"demo corpus {folder} was made by another version of "
                      f"analysis.demo (this one is version {GENERATOR_VERSION}); it is "
                      "used as it is: delete the folder to regenerate it", AnalysisWarning,
                      stacklevel=3)
    return None


def _check_duration(duration_s) -> None:
    if not (isinstance(duration_s, (int, float, np.number)) and math.isfinite(duration_s)
            and duration_s >= 3.0):
        raise ParameterError(f"duration_s={duration_s!r}: each demo recording must be at least "
                             f"3 s long (smoke size {SMOKE_DURATION_S:g} s, default "
                             f"{DEFAULT_DURATION_S:g} s)")


def _check_lag(lag) -> int:
    if isinstance(lag, bool) or not isinstance(lag, (int, np.integer)) or abs(lag) > 15:
        raise ParameterError(f"gesture_lag_frames={lag!r} must be an integer number of frames "
                             "in -15..15 (±0.5 s at 30 fps; 0 = no planted lag)")
    return int(lag)


def default_root(seed: int, duration_s: float, n_train: int = 3, n_test: int = 1,
                 gesture_lag_frames: int = 0) -> Path:
    """Cache folder of a demo corpus: ``<data_dir>/demo/seed<seed>-<duration>s``.

    ``-<n_train>x<n_test>`` is appended when the split differs from the default 3 train +
    1 test, and ``-lag<L>`` for a planted gesture lag, so that different corpora never share a
    folder.
    """
    name = f"seed{seed}-{duration_s:g}s"
    if (n_train, n_test) != (3, 1):
        name += f"-{n_train}x{n_test}"
    if gesture_lag_frames:
        name += f"-lag{gesture_lag_frames}"
    return config.data_dir() / "demo" / name


def build_demo_corpus(seed: int = 0, duration_s: float = DEFAULT_DURATION_S, *, n_train: int = 3,
                      n_test: int = 1, root: Path | None = None, gesture_lag_frames: int = 0
                      ) -> Path:
    """Build (or find in the cache) the demo corpus and return its manifest path.

    Parameters
    ----------
    seed : int
        Non-negative; the corpus is a deterministic function of (seed, duration, split).
    duration_s : float
        Length of every recording, seconds (>= 3).
    n_train, n_test : int
        Number of train and test stories (>= 1 each). A ``synth1`` recording (audio only) is
        always added.
    root : Path, optional
        Corpus folder; default :func:`default_root`.
    gesture_lag_frames : int
        Planted lag of gestures behind their prosody pattern (see :func:`generate_recording`);
        0 (default) is the ordinary demo speaker, byte-identical to earlier builds.

    Returns
    -------
    Path
        ``<root>/manifest.yaml``.

    Raises
    ------
    ParameterError
        Bad ``seed``, ``duration_s``, ``n_train`` or ``n_test``.
    ManifestError
        ``root`` exists but is not a complete corpus (e.g. left over by a crash). It is never
        rebuilt over: delete it to regenerate.

    Notes
    -----
    A complete corpus (manifest present, every file matching its sha256) is returned
    untouched. An empty ``root`` folder is replaced. A new corpus is written into a hidden
    temporary sibling folder and renamed into place in one step, so an interrupted build
    never leaves a half-written corpus at ``root``. Two builds with the same arguments are
    byte-identical (wav via :mod:`wave`, csv with 6 fixed decimals, yaml in a fixed key order,
    npz with fixed zip timestamps).

    Examples
    --------
    >>> from analysis.corpus import load_manifest          # doctest: +SKIP
    >>> corpus = load_manifest(build_demo_corpus(seed=0, duration_s=10))  # doctest: +SKIP
    """
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ParameterError(f"seed={seed!r} must be a non-negative integer")
    _check_duration(duration_s)
    for name, val in (("n_train", n_train), ("n_test", n_test)):
        if not isinstance(val, (int, np.integer)) or isinstance(val, bool) or val < 1:
            raise ParameterError(f"{name}={val!r} must be a positive integer (the paper: 3 train, "
                                 "1 test)")
    seed, duration_s = int(seed), float(duration_s)
    lag = _check_lag(gesture_lag_frames)
    root = Path(root) if root is not None else default_root(seed, duration_s, n_train, n_test, lag)
    if root.exists():
        if root.is_dir() and not any(root.iterdir()):
            root.rmdir()
        else:
            problem = _check_complete(root) if root.is_dir() else "it is not a folder"
            if problem is None:
                return root / MANIFEST_NAME
            raise ManifestError(
                f"demo corpus folder {root} is incomplete or damaged ({problem}), probably left "
                "by an interrupted build; it is never rebuilt over: delete that folder and run "
                "again to regenerate it")
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{root.name}.building-", dir=root.parent))
    try:
        os.chmod(tmp, 0o755)                     # mkdtemp makes it private
        _write_corpus(tmp, seed, duration_s, int(n_train), int(n_test), lag)
        try:
            os.rename(tmp, root)
        except OSError:
            # someone else finished the same corpus first: use theirs if it is complete
            if root.is_dir() and _check_complete(root) is None:
                shutil.rmtree(tmp, ignore_errors=True)
                return root / MANIFEST_NAME
            raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return root / MANIFEST_NAME


def resolve_manifest(spec: str | Path, *, seed: int = 0, smoke: bool = False,
                     gesture_source: str = "csv") -> Path:
    """Turn a notebook's ``manifest`` parameter into a manifest path.

    Parameters
    ----------
    spec : str or Path
        ``"demo"`` (any case): the demo speaker, built or taken from the cache. Otherwise a
        manifest file, or a folder holding ``manifest.yaml``; a relative path is looked up
        in the current directory, then in the project root; a bare name ``x`` also matches
        ``data_manifests/x.yaml``.
    seed : int
        Seed of the demo corpus (ignored for other manifests).
    smoke : bool
        Demo corpus of :data:`SMOKE_DURATION_S` instead of :data:`DEFAULT_DURATION_S` per
        recording (ignored for other manifests).
    gesture_source : {"csv", "video"}
        Where the demo speaker's head angles come from: its pose csv files (the planted
        truth), or tracked from its rendered stereo video (:func:`build_demo_stereo`, every
        posed recording; the paper's own front end, §2.1). Ignored for other manifests.

    Returns
    -------
    Path
        An existing manifest file (absolute).

    Raises
    ------
    ManifestError
        Nothing found at ``spec``.
    """
    if gesture_source not in ("csv", "video"):
        raise ParameterError(f"gesture_source={gesture_source!r}: use 'csv' (the pose files) "
                             "or 'video' (tracked from the demo's stereo video)")
    if isinstance(spec, str) and spec.strip().lower() == "demo":
        duration = SMOKE_DURATION_S if smoke else DEFAULT_DURATION_S
        if gesture_source == "video":
            return build_demo_stereo(seed, duration)
        return build_demo_corpus(seed, duration)
    if not isinstance(spec, (str, os.PathLike)) or not str(spec).strip():
        raise ManifestError(f"manifest={spec!r}: pass 'demo' for the built-in demo speaker, or "
                            "the path to a corpus manifest YAML (see data_manifests/README.md)")
    p = Path(spec).expanduser()
    candidates = [p] if p.is_absolute() else [Path.cwd() / p, config.project_root() / p]
    if not p.is_absolute() and len(p.parts) == 1 and not p.suffix:
        candidates.append(config.manifests_dir() / f"{p.name}.yaml")
    for c in candidates:
        if c.is_dir() and (c / MANIFEST_NAME).is_file():
            return (c / MANIFEST_NAME).resolve()
        if c.is_file():
            return c.resolve()
    looked = ", ".join(str(c) for c in dict.fromkeys(candidates))
    raise ManifestError(f"manifest {str(spec)!r} not found (looked at {looked}): pass 'demo' "
                        "for the built-in demo speaker, or the path to a corpus manifest YAML "
                        "(see data_manifests/README.md)")


# ---------------------------------------------------------------------------------------------
# stereo video of the demo speaker (issue 13): the paper's own front end, with known truth
# ---------------------------------------------------------------------------------------------

#: Baseline of the demo's rectified stereo pair (m). Choice: 0.08 m, a desktop stereo rig's
#: spacing; with the render's front camera (1 m, fx = 2.9·H) it gives ≈ 1.9·H·0.08 px ≈ 110 px
#: of disparity at 640×480, well inside the SGBM search range.
STEREO_BASELINE_M = 0.08
#: Image size of the demo stereo video (pixels), the issue's benchmark size.
STEREO_SIZE = (640, 480)
#: Folder name of the stereo corpus inside a demo corpus folder.
STEREO_DIR = "stereo"


def stereo_cameras(size=STEREO_SIZE, baseline: float = STEREO_BASELINE_M):
    """The demo's rectified pair ``(left, right)``: the render's front camera and one
    ``baseline`` m to its right (:meth:`analysis.render.CameraSpec.stereo_pair`)."""
    from analysis.render import CameraSpec
    return CameraSpec.front(tuple(size)).stereo_pair(baseline)


def _write_video(path: Path, frames: np.ndarray, fps: float) -> None:
    """Lossless FFV1 in Matroska (OpenCV's FFmpeg backend): the frames are ground truth for
    the tracker, so compression artefacts must not be mixed into its error."""
    import cv2
    h, w = frames.shape[1:3]
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), float(fps), (w, h))
    if not vw.isOpened():
        raise ManifestError(f"cannot write {path}: OpenCV has no FFV1 encoder here; install "
                            "opencv with FFmpeg support")
    for f in frames:
        vw.write(np.ascontiguousarray(f[:, :, ::-1]))
    vw.release()


def build_demo_stereo(seed: int = 0, duration_s: float = DEFAULT_DURATION_S, *,
                      recordings=None, size=STEREO_SIZE,
                      baseline: float = STEREO_BASELINE_M) -> Path:
    """Render the demo speaker's true head angles as rectified stereo video; return a manifest.

    The demo corpus (:func:`build_demo_corpus`) is built or found first; then each chosen
    recording's ``pose/<id>.csv`` angles are rendered by :func:`analysis.render.render_frames`
    from :func:`stereo_cameras` into ``<corpus>/stereo/<W>x<H>-b<baseline>/`` as
    ``<id>_left.mkv``, ``<id>_right.mkv`` (FFV1, lossless, 30 fps), with ``calibration.yaml``
    (``fx, fy, cx, cy, baseline`` of the pair) and a ``manifest.yaml`` that is the demo
    manifest with those recordings' pose given as ``{format: stereo-video, left, right,
    calibration}`` (other recordings keep their csv pose). Cached like the corpus: a complete
    folder is reused; a new one is written to a temporary sibling and renamed into place.

    Parameters
    ----------
    seed, duration_s
        As for :func:`build_demo_corpus`.
    recordings : list of str, optional
        Recording ids to render; default every recording with a pose (train and test).
        Rendering costs ≈ 0.15 s per stereo frame on a 2-core machine, so tests render one.
    size : (width, height)
    baseline : float, metres

    Returns
    -------
    Path
        The stereo manifest. Its recordings' true angles stay in the corpus's csv files.
    """
    from analysis.render import render_frames
    from analysis.corpus.io import read_pose_csv

    corpus_manifest = build_demo_corpus(seed, duration_s)
    corpus_root = corpus_manifest.parent
    doc = yaml.safe_load(corpus_manifest.read_text(encoding="utf-8"))
    posed = [r["id"] for r in doc["recordings"] if "pose" in r]
    chosen = posed if recordings is None else list(recordings)
    unknown = [r for r in chosen if r not in posed]
    if unknown or not chosen:
        raise ParameterError(f"recordings={recordings!r}: choose among the posed demo "
                             f"recordings {', '.join(posed)}")
    w, h = (int(v) for v in size)
    name = f"{w}x{h}-b{baseline:g}-" + "-".join(sorted(chosen))
    root = corpus_root / STEREO_DIR / name
    if (root / MANIFEST_NAME).is_file():
        return root / MANIFEST_NAME
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.building-", dir=root.parent))
    try:
        os.chmod(tmp, 0o755)
        left_cam, right_cam = stereo_cameras((w, h), baseline)
        calib = {"fx": left_cam.fx, "fy": left_cam.fy, "cx": left_cam.cx, "cy": left_cam.cy,
                 "baseline": float(baseline)}
        (tmp / "calibration.yaml").write_text(yaml.safe_dump(calib, sort_keys=False))
        recs = []
        for r in doc["recordings"]:
            r = {k: (dict(v, path=f"../../{v['path']}") if isinstance(v, dict) else v)
                 for k, v in r.items()}
            if r["id"] in chosen:
                angles, fps, _ = read_pose_csv(corpus_root / "pose" / f"{r['id']}.csv")
                for side, cam in (("left", left_cam), ("right", right_cam)):
                    frames = render_frames(angles, camera=cam, fps=fps, seed=seed)
                    _write_video(tmp / f"{r['id']}_{side}.mkv", frames, fps)
                r["pose"] = {"format": "stereo-video", "left": f"{r['id']}_left.mkv",
                             "right": f"{r['id']}_right.mkv", "calibration": "calibration.yaml"}
            recs.append(r)
        doc = dict(doc, name=doc["name"] + "-stereo",
                   description=doc["description"] + f" Stereo video of {', '.join(chosen)} "
                   f"rendered by analysis.render ({w}x{h}, baseline {baseline:g} m); the true "
                   "angles are the corpus's pose csv files.",
                   recordings=recs)
        (tmp / MANIFEST_NAME).write_text(yaml.safe_dump(doc, sort_keys=False, width=100),
                                         encoding="utf-8")
        try:
            os.rename(tmp, root)
        except OSError:
            if (root / MANIFEST_NAME).is_file():
                shutil.rmtree(tmp, ignore_errors=True)
                return root / MANIFEST_NAME
            raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return root / MANIFEST_NAME
