"""Speech-timing metrics (issue 24): does the head move *when and as much as* the speech does?

The paper's distances ε_e/ε_m (:mod:`analysis.evaluation.metrics`) compare poses frame by frame
and reward a head near the mean; they cannot see whether the head moves when the speech does.
Two measures of the field do:

:func:`speech_speed_corr`
    Correlation of the head's windowed angular speed with the speech's windowed intensity (or
    pitch) over active frames; Table 1 ranks ``speech_speed_gap = |r_system − r_original|``.
:func:`beat_align`
    BEAT/EMAGE's beat-alignment score: how close the minima of the motion's velocity (motion
    beats) fall to audio onsets.

Angles are ``(n_frames, 3)`` degrees at the gesture rate ``fps``; prosody channels are f^p's
columns brought to the same rate (:func:`analysis.features.prosody.to_gesture_rate`).
"""

from __future__ import annotations

import numpy as np

from analysis.core.errors import ParameterError
from analysis.evaluation.metrics import angular_speed

__all__ = ["SPEECH_WINDOW_S", "BEAT_SIGMA_S", "windowed_mean", "speech_speed_series",
           "speech_speed_corr", "motion_beats", "audio_onsets", "beat_align_frames", "beat_align"]


def _fps(fps) -> float:
    f = float(fps)
    if not np.isfinite(f) or f <= 0:
        raise ParameterError(f"fps={fps!r} must be a positive frame rate (frames per second)")
    return f


def _one(x, name: str, min_frames: int = 1) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] < min_frames:
        raise ParameterError(f"{name} must have shape (n_frames >= {min_frames}, n_axes), got "
                             f"{np.shape(x)}")
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"{name} contains NaN or inf; interpolate or drop untracked frames")
    return a


#: Window of :func:`speech_speed_corr`, seconds (issue 24 measured the coupling at 1 s).
SPEECH_WINDOW_S = 1.0
#: σ of :func:`beat_align`, seconds (0.1 s: the beat-consistency default of the co-speech
#: gesture literature that follows BEAT; 3 frames at 30 fps).
BEAT_SIGMA_S = 0.1


def windowed_mean(x, window: int, mask=None) -> np.ndarray:
    """Centred moving average over ``window`` frames, optionally over masked frames only.

    Parameters
    ----------
    x : array_like, shape (n,)
    window : int >= 1
        Frames; the window of frame k is ``[k − ⌊w/2⌋, k − ⌊w/2⌋ + w)`` clipped to the sequence.
    mask : array_like of bool, shape (n,), optional
        Only frames where it is True enter the averages.

    Returns
    -------
    ndarray, shape (n,)
        The mean of the window's (masked) frames; NaN where the window holds none.
    """
    v = np.asarray(x, dtype=np.float64).ravel()
    if not isinstance(window, (int, np.integer)) or window < 1:
        raise ParameterError(f"window={window!r} must be a positive integer (frames)")
    m = np.ones(v.size) if mask is None else np.asarray(mask, dtype=np.float64).ravel()
    if m.shape != v.shape:
        raise ParameterError(f"mask has {m.size} frames, the signal {v.size}")
    lo = np.clip(np.arange(v.size) - window // 2, 0, v.size)
    hi = np.clip(lo + window, 0, v.size)
    cs = np.concatenate([[0.0], np.cumsum(np.where(m > 0, v, 0.0))])
    cm = np.concatenate([[0.0], np.cumsum(m > 0)])
    num, den = cs[hi] - cs[lo], cm[hi] - cm[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.maximum(den, 1), np.nan)


def speech_speed_series(angles, speech, active=None, fps: float = 30.0,
                        window_s: float = SPEECH_WINDOW_S, pauses: str = "exclude"):
    """The two windowed series :func:`speech_speed_corr` correlates, and where they count.

    ``pauses="exclude"`` (default): the speech is averaged over the active frames of each
    window and only active frames count. ``pauses="quiet"``: every inactive frame takes the
    quietest active value of the channel (a pause is silence; the N(0, 1) gap fill of f^p is
    discarded), the speech is averaged over whole windows and every frame counts — the head's
    speed then also answers *whether* there is speech, not only how loud it is.

    Returns
    -------
    speed : ndarray (n,) — the head's angular speed (:func:`angular_speed`, frame 0 repeats
        frame 1's) averaged over ``window_s``, deg/s
    speech : ndarray (n,) — the speech channel averaged over the *active* frames of the window
    valid : ndarray (n,) bool — active frames whose window holds active speech
    """
    a = _one(angles, "angles", min_frames=2)
    x = np.asarray(speech, dtype=np.float64).ravel()
    if x.size != a.shape[0]:
        raise ParameterError(f"speech has {x.size} frames but angles has {a.shape[0]}; resample "
                             "the prosody to the gesture rate (to_gesture_rate) first")
    m = np.ones(x.size, bool) if active is None else np.asarray(active, bool).ravel()
    if m.shape != x.shape:
        raise ParameterError(f"active has {m.size} frames, expected {x.size}")
    if not np.all(np.isfinite(x[m])):
        raise ParameterError("speech contains NaN or inf on active frames")
    w = max(1, int(round(float(window_s) * _fps(fps))))
    sp = angular_speed(a, fps)
    sp = np.concatenate([sp[:1], sp])
    if pauses == "quiet":
        floor = x[m].min() if m.any() else 0.0
        xs = windowed_mean(np.where(m, x, floor), w)
        return windowed_mean(sp, w), xs, np.ones(x.size, bool)
    if pauses != "exclude":
        raise ParameterError(f"pauses={pauses!r}: choose 'exclude' or 'quiet'")
    xs = windowed_mean(np.where(m, x, 0.0), w, mask=m)
    return windowed_mean(sp, w), xs, m & np.isfinite(xs)


def _pearson(u, v) -> float:
    u, v = u - u.mean(), v - v.mean()
    scale = max(np.abs(u).max(initial=0.0), 1e-300), max(np.abs(v).max(initial=0.0), 1e-300)
    d = np.sqrt((u @ u) * (v @ v))
    if d <= 0 or min(scale) < 1e-12:
        return 0.0
    return float(np.clip(u @ v / d, -1.0, 1.0))


def speech_speed_corr(angles, speech, active=None, fps: float = 30.0,
                      window_s: float = SPEECH_WINDOW_S, pauses: str = "exclude") -> float:
    """Correlation of the head's windowed angular speed with the speech's windowed loudness.

    Does the head move *more when the speech is louder* (or higher)? Both series are averaged
    over centred windows of ``window_s`` (1 s: the scale of a prosodic phrase, at which issue 24
    measured +0.33 … +0.47 per clip on a 3DMM speaker and −0.17 … +0.12 on a mocap one); the
    speech is averaged over the active frames of each window only, so the N(0, 1) gap fill of
    §2.2 never enters; the Pearson correlation is taken over active frames whose window holds
    speech.

    Parameters
    ----------
    angles : array_like, shape (n, 3), degrees
    speech : array_like, shape (n,)
        One prosody channel at the gesture rate: the intensity I of f^p (Table 1's
        ``speech_speed_corr``) or the pitch P (``speech_speed_corr_pitch``).
    active : array_like of bool, shape (n,), optional — active-utterance mask (all frames)
    fps, window_s : float
    pauses : {"exclude", "quiet"}
        :func:`speech_speed_series`. Table 1 reports both: ``speech_speed_corr`` (active frames,
        as issue 24 specifies: does the head move more when the speech is louder?) and
        ``speech_speed_corr_all`` (pauses as silence, all frames: does the head move when there
        is speech?). Choice: both, because on the styletalk andrew clips the coupling lives in
        the second (1-s windows, raw intensity over all frames: +0.38 and +0.10 per clip) and
        not in the first (−0.07 pooled).

    Returns
    -------
    float in [−1, 1]
        0 for a frozen head (no variance to correlate). Table 1 ranks ``speech_speed_gap`` =
        ``|r_system − r_original|`` (↓).
    """
    sp, xs, valid = speech_speed_series(angles, speech, active, fps, window_s, pauses)
    if valid.sum() < 3:
        raise ParameterError("speech_speed_corr needs at least 3 active frames")
    return _pearson(sp[valid], xs[valid])


def motion_beats(angles, fps: float = 30.0, smooth_s: float = 1 / 15, order_s: float = 1 / 6
                 ) -> np.ndarray:
    """Motion beats: frames where the head's angular speed has a local minimum.

    BEAT's and AI Choreographer's *kinematic beats* (the velocity minima of the joints), here of
    the head's Euler angles: the speed (:func:`angular_speed`, frame 0 repeats frame 1's) is
    Gaussian-smoothed with σ = ``smooth_s`` (2 frames at 30 fps, against tracking jitter) and a
    frame is a beat when it is the strict minimum of the ±``order_s`` neighbourhood (5 frames
    at 30 fps) and the speed changes at all there (a frozen head has no beats).

    Returns
    -------
    ndarray of int64 — frame indices, increasing
    """
    from scipy.ndimage import gaussian_filter1d  # scipy.ndimage only here: saves start-up

    a = _one(angles, "angles", min_frames=3)
    f = _fps(fps)
    sp = angular_speed(a, f)
    sp = np.concatenate([sp[:1], sp])
    sig = float(smooth_s) * f
    if sig > 0:
        sp = gaussian_filter1d(sp, sig, mode="nearest")
    k = max(1, int(round(float(order_s) * f)))
    # over the ±k window (beyond the ends: nothing): the least of the others, and the largest
    # finite sample, by shifted minima / maxima (exact: no window copies)
    n = sp.size
    hi = np.pad(sp, k, mode="constant", constant_values=np.inf)
    lo = np.pad(np.where(np.isfinite(sp), sp, -np.inf), k, mode="constant",
                constant_values=-np.inf)
    others, top = np.full(n, np.inf), np.full(n, -np.inf)
    for j in range(2 * k + 1):
        if j != k:
            np.minimum(others, hi[j:j + n], out=others)
        np.maximum(top, lo[j:j + n], out=top)
    beat = (sp < others) & (top - sp > 1e-9 * max(sp.max(initial=0.0), 1e-300))
    return np.flatnonzero(beat).astype(np.int64)


def audio_onsets(intensity, active=None, fps: float = 30.0, min_gap_s: float = 0.2
                 ) -> np.ndarray:
    """Audio onsets from the intensity contour: peaks of its rise, on active frames.

    The onset strength is the half-wave rectified first difference of the intensity (a rise in
    loudness: a syllable starting). Peaks of it (:func:`scipy.signal.find_peaks`) at least
    ``min_gap_s`` apart (0.2 s: at most 5 syllables/s), above the median strength of the active
    frames, and on active frames, are the onsets. Choice: the intensity of f^p rather than a
    spectral flux of the waveform, because f^p is what every system and the evaluation already
    hold (the wav is not in :class:`~analysis.evaluation.table1.HeldOutRecording`).

    Parameters
    ----------
    intensity : array_like, shape (n,) — I of f^p at the gesture rate
    active : array_like of bool, shape (n,), optional

    Returns
    -------
    ndarray of int64 — frame indices, increasing
    """
    from scipy.signal import find_peaks  # only here: saves start-up

    x = np.asarray(intensity, dtype=np.float64).ravel()
    m = np.ones(x.size, bool) if active is None else np.asarray(active, bool).ravel()
    if m.shape != x.shape:
        raise ParameterError(f"active has {m.size} frames, the intensity {x.size}")
    on = np.zeros(x.size)
    on[1:] = np.maximum(np.diff(np.where(m, x, 0.0)), 0.0)
    on[1:][~(m[1:] & m[:-1])] = 0.0          # rises across an utterance edge are not onsets
    if not np.any(on > 0):
        return np.zeros(0, dtype=np.int64)
    height = float(np.median(on[m])) if m.any() else 0.0
    peaks, _ = find_peaks(on, height=max(height, 1e-12),
                          distance=max(1, int(round(min_gap_s * _fps(fps)))))
    return peaks[m[peaks]].astype(np.int64)


def beat_align_frames(beats, onsets, n_frames: int, fps: float = 30.0,
                      sigma_s: float = BEAT_SIGMA_S) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame parts of :func:`beat_align`: ``(is_beat, score)``, both shape (n_frames,).

    ``score[b] = exp(−min_a (b − a)² / (2 σ²))`` at each motion beat b (times in seconds, a over
    the onsets), 0 elsewhere; :func:`beat_align` is ``score.sum() / is_beat.sum()``. Pooling the
    two sums over recordings (or bootstrap blocks) gives the pooled score.
    """
    b = np.asarray(beats, dtype=np.int64).ravel()
    o = np.asarray(onsets, dtype=np.float64).ravel()
    ind, val = np.zeros(int(n_frames)), np.zeros(int(n_frames))
    if b.size and (b.min() < 0 or b.max() >= n_frames):
        raise ParameterError(f"beats must be frame indices in [0, {n_frames})")
    ind[b] = 1.0
    if b.size and o.size:
        f, sig = _fps(fps), float(sigma_s)
        if not sig > 0:
            raise ParameterError(f"sigma_s={sigma_s!r} must be > 0 (seconds)")
        o = np.sort(o)
        j = np.clip(np.searchsorted(o, b), 1, max(o.size - 1, 1))
        d = np.minimum(np.abs(b - o[j - 1]), np.abs(b - o[np.minimum(j, o.size - 1)])) / f
        val[b] = np.exp(-d ** 2 / (2 * sig ** 2))
    return ind, val


def beat_align(angles, intensity, active=None, fps: float = 30.0,
               sigma_s: float = BEAT_SIGMA_S) -> float:
    """Beat-alignment score of head motion against speech onsets (↑, in [0, 1]).

    The score of co-speech gesture work — BEAT (Liu et al., "BEAT: A Large-Scale Semantic and
    Emotional Multi-Modal Dataset for Conversational Gestures Synthesis", ECCV 2022) and EMAGE
    (Liu et al., CVPR 2024) — after the beat-align formula of AI Choreographer (Li et al.,
    "AI Choreographer: Music Conditioned 3D Dance Generation with AIST++", ICCV 2021), with the
    roles as in BEAT (each *motion* beat looks for its nearest *audio* beat):

    ``BA = 1/|B_m| Σ_{b ∈ B_m} exp(−min_{a ∈ B_a} ‖b − a‖² / (2σ²))``

    B_m: :func:`motion_beats` (velocity minima), B_a: :func:`audio_onsets`, times in seconds,
    σ = ``sigma_s``. A head whose speed minima sit on the onsets scores 1; a frozen head (no
    beats) or speech without onsets scores 0. Beats are taken over the whole recording.
    """
    a = _one(angles, "angles", min_frames=3)
    ind, val = beat_align_frames(motion_beats(a, fps), audio_onsets(intensity, active, fps),
                                 a.shape[0], fps, sigma_s)
    return float(val.sum() / ind.sum()) if ind.sum() else 0.0
