"""A face that speaks and blinks, for stimuli: jaw opening from the speech, seeded blinks.

A subject of the A-B test should judge the head motion, not notice a dead face: a mouth that
stays shut under speech, eyes that never blink. These two tracks drive
``HeadRenderer(style="stimulus")`` (:mod:`analysis.render.frames`); both depend only on the
speech and the seed — never on the motion — so the two clips of an A-B pair (the same
segment, two systems) get the very same mouth and blinks, and neither can be a cue.
"""

from __future__ import annotations

import numpy as np

from analysis.core.errors import RenderError

__all__ = ["mouth_opening", "blinks"]


def mouth_opening(samples, sr: int, n_frames: int, fps: float = 30.0, *,
                  range_db: float = 25.0, smooth_frames: int = 3) -> np.ndarray:
    """Jaw opening per video frame, in [0, 1], from the speech's intensity.

    Frame ``k`` takes the RMS level of the samples it covers (``[k/fps, (k+1)/fps)`` s). The
    level is read against the recording's own loud speech (its 95th-percentile frame level,
    choice: robust to a few peaks, independent of the recording gain): that level and above
    open the jaw fully, ``range_db`` below it (and silence) keeps it shut, linear in dB between
    (loudness is heard on a log scale, and the mouth opens wider for louder, open vowels). A
    centred moving average over ``smooth_frames`` frames keeps the jaw from jittering.

    Parameters
    ----------
    samples : array_like, shape (n_samples,), float
        Mono speech, any scale.
    sr : int
        Sample rate, Hz.
    n_frames : int
        Video frames; frames past the end of the audio are silent (closed).
    fps : float
    range_db, smooth_frames
        As above.

    Returns
    -------
    ndarray, shape (n_frames,), float in [0, 1]

    Examples
    --------
    >>> sr = 8000
    >>> t = np.arange(sr) / sr
    >>> x = np.where(t >= 0.5, np.sin(2 * np.pi * 200 * t), 0.0)   # silence, then a tone
    >>> m = mouth_opening(x, sr, 30, 30.0, smooth_frames=1)
    >>> float(m[:15].max()), bool(m[15:].min() > 0.98)
    (0.0, True)
    """
    x = np.asarray(samples, dtype=np.float64)
    if x.ndim != 1:
        raise RenderError(f"samples must be mono, shape (n_samples,), got {x.shape}")
    if not (isinstance(sr, (int, np.integer)) and sr > 0) or not np.isfinite(fps) or fps <= 0:
        raise RenderError(f"sr={sr!r} and fps={fps!r} must be positive (sr an integer)")
    if n_frames < 0 or not range_db > 0 or smooth_frames < 1:
        raise RenderError(f"n_frames={n_frames}, range_db={range_db}, smooth_frames="
                          f"{smooth_frames}: need n_frames ≥ 0, range_db > 0, smooth_frames ≥ 1")
    edges = np.round(np.arange(n_frames + 1) * sr / fps).astype(np.int64)
    edges = np.clip(edges, 0, x.size)
    sq = np.concatenate([[0.0], np.cumsum(x ** 2)])
    counts = np.diff(edges)
    power = np.where(counts > 0, (sq[edges[1:]] - sq[edges[:-1]]) / np.maximum(counts, 1), 0.0)
    if not np.any(power > 0):
        return np.zeros(n_frames)
    level = 10 * np.log10(np.maximum(power, 1e-20))
    ref = np.percentile(level[power > 0], 95)
    out = np.clip((level - (ref - range_db)) / range_db, 0.0, 1.0)
    out[power <= 0] = 0.0
    if smooth_frames > 1:
        kernel = np.ones(smooth_frames) / smooth_frames
        out = np.convolve(np.pad(out, smooth_frames // 2, mode="edge"), kernel, "valid")[:n_frames]
    return np.clip(out, 0.0, 1.0)


def blinks(n_frames: int, fps: float = 30.0, *, seed: int = 0, mean_interval_s: float = 4.0,
           min_interval_s: float = 1.5, duration_s: float = 0.15) -> np.ndarray:
    """Frames with the eyes closed: seeded blinks now and then.

    Blink onsets form a renewal process: intervals ``min_interval_s`` + an exponential of mean
    ``mean_interval_s − min_interval_s`` (choice: adults in conversation blink ~15 times a
    minute, never twice within a second or so), the first one after ~U(0.3, 1)·mean; each
    blink closes the eyes for ``duration_s`` (at least one frame).

    Parameters
    ----------
    n_frames : int
    fps : float
    seed : int
        The same seed gives the same blinks (the clips of an A-B pair share them).
    mean_interval_s, min_interval_s, duration_s : float
        As above; ``0 < duration_s < min_interval_s <= mean_interval_s``.

    Returns
    -------
    ndarray of bool, shape (n_frames,)
    """
    if not 0 < duration_s < min_interval_s <= mean_interval_s:
        raise RenderError(f"need 0 < duration_s ({duration_s}) < min_interval_s ({min_interval_s})"
                          f" <= mean_interval_s ({mean_interval_s})")
    if n_frames < 0 or not np.isfinite(fps) or fps <= 0:
        raise RenderError(f"n_frames={n_frames} must be ≥ 0 and fps={fps!r} positive")
    rng = np.random.default_rng(seed)
    closed = np.zeros(n_frames, dtype=bool)
    length = max(1, int(round(duration_s * fps)))
    t = rng.uniform(0.3, 1.0) * mean_interval_s
    while t * fps < n_frames:
        k = int(round(t * fps))
        closed[k:k + length] = True
        t += min_interval_s + rng.exponential(mean_interval_s - min_interval_s)
    return closed
