"""The planted patterns of the demo speaker: the hidden joint-pattern chain, its gestures, its F0.

Everything here is drawn from the one ``rng`` of a recording, in a fixed order
(:func:`draw_timeline`, then :func:`draw_pose`, then :func:`draw_f0`, then the speech of
:mod:`analysis.demo.audio`): the demo corpus is a byte-stable function of its seed.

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
with its length would be two patterns to Stage I.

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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "GESTURE_PATTERNS", "PROSODY_PATTERNS", "JointPattern", "JOINT_PATTERNS", "JOINT_TRANSITIONS",
    "POSE_FPS", "F0_RATE_HZ", "MIN_GESTURE_S", "Timeline", "draw_sequence", "draw_timeline",
    "gesture_shape", "draw_pose", "frame_labels", "f0_track", "smooth", "draw_f0",
]

#: Video frame rate (fps) of the planted pose and labels, and rate of the planted F0 track (Hz).
POSE_FPS = 30.0
F0_RATE_HZ = 100.0
#: Shortest gesture segment (s): the paper's N = 10 states at 30 fps (§3.1).
MIN_GESTURE_S = 1.0 / 3.0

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

def _unit_durations(pattern: JointPattern, rng: np.random.Generator) -> list[float]:
    return [float(rng.uniform(lo, hi)) for lo, hi in pattern.durations_s]


def draw_sequence(duration_s: float, rng: np.random.Generator) -> list[tuple[int, list[float]]]:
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
class Timeline:
    """The planted segmentation of one recording (S sub-units in L joint patterns)."""

    bounds: np.ndarray      # (S + 1,) prosody sub-unit boundaries, s
    gbounds: np.ndarray     # (S + 1,) gesture sub-unit boundaries, s
    prosody: np.ndarray     # (S,) prosody pattern index
    gesture: np.ndarray     # (S,) gesture pattern index
    joint: np.ndarray       # (S,) joint pattern index of the sub-unit
    unit_start: np.ndarray  # (L + 1,) indices into bounds where joint patterns start (+ end)


def draw_timeline(duration_s: float, rng: np.random.Generator, lag_s: float = 0.0) -> Timeline:
    """Draw the hidden joint-pattern sequence and its prosody and gesture boundaries.

    Gesture boundaries lead or lag the prosody boundaries by ``U(−100, 100)`` ms each, plus
    ``lag_s`` (a planted lag, issue 11), never closer than :data:`MIN_GESTURE_S` to the next.
    """
    seq = draw_sequence(duration_s, rng)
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
    return Timeline(bounds, gb, np.array(pros), np.array(gest), np.array(joint),
                     np.array(starts))


# ---------------------------------------------------------------------------------------------
# head pose
# ---------------------------------------------------------------------------------------------

def gesture_shape(g: int, u: np.ndarray) -> np.ndarray:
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


def draw_pose(tl: Timeline, n_frames: int, rng: np.random.Generator) -> np.ndarray:
    """Head angles (n_frames, 3), degrees, at :data:`POSE_FPS`: each gesture segment's shape
    with a random amplitude and time warp, plus white noise on every angle."""
    t = np.arange(n_frames) / POSE_FPS
    angles = np.zeros((n_frames, 3))
    for i, g in enumerate(tl.gesture):
        a, b = tl.gbounds[i], tl.gbounds[i + 1]
        k = slice(np.searchsorted(t, a, "left"), np.searchsorted(t, b, "left"))
        amp = rng.uniform(*_AMP_RANGE)
        w = rng.uniform(-_WARP_MAX, _WARP_MAX)
        u = (t[k] - a) / (b - a)
        u = np.clip(u + w * np.sin(2 * np.pi * u) / (2 * np.pi), 0.0, 1.0)
        angles[k] = amp * gesture_shape(int(g), u)
    angles += rng.normal(0.0, _POSE_NOISE_DEG, size=angles.shape)
    return angles


def frame_labels(bounds: np.ndarray, values: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Label (int64) of the segment ``[bounds[i], bounds[i+1])`` holding each time."""
    idx = np.clip(np.searchsorted(bounds, times, "right") - 1, 0, len(values) - 1)
    return np.asarray(values, dtype=np.int64)[idx]


# ---------------------------------------------------------------------------------------------
# F0
# ---------------------------------------------------------------------------------------------

def f0_track(tl: Timeline, times: np.ndarray, scale: np.ndarray, vfrac: np.ndarray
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


def smooth(x: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average over ``width`` samples (edges average what is available)."""
    if width <= 1:
        return np.array(x, dtype=np.float64)
    c = np.concatenate([[0.0], np.cumsum(x, dtype=np.float64)])
    n = x.size
    lo = np.clip(np.arange(n) - width // 2, 0, n)
    hi = np.clip(np.arange(n) - width // 2 + width, 0, n)
    return (c[hi] - c[lo]) / (hi - lo)


def draw_f0(tl: Timeline, n_f0: int, rng: np.random.Generator
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The planted F0 track at :data:`F0_RATE_HZ` and what the speech synthesis needs of it.

    Returns
    -------
    f0 : ndarray, shape (n_f0,), Hz
        0 where unvoiced; joins smoothed over 50 ms inside voiced runs.
    f0_filled : ndarray, shape (n_f0,), Hz
        ``f0`` with unvoiced frames holding the last voiced value (the glottal source's rate).
    vfrac : ndarray, shape (S,)
        Voiced fraction of each ``low-flat`` sub-unit (drawn for every sub-unit).
    """
    tf0 = np.arange(n_f0) / F0_RATE_HZ
    scale = rng.uniform(*_F0_SCALE_RANGE, size=len(tl.prosody))
    vfrac = rng.uniform(*_LOWFLAT_VOICED, size=len(tl.prosody))
    f0, voiced = f0_track(tl, tf0, scale, vfrac)
    # smooth joins over 50 ms inside voiced runs (unvoiced frames hold the nearest value)
    idx = np.where(voiced, np.arange(n_f0), 0)
    np.maximum.accumulate(idx, out=idx)
    held = f0[idx]
    f0 = np.where(voiced, np.exp(smooth(np.log(held), 5)), 0.0)
    f0_filled = np.where(voiced, f0, held)
    return f0, f0_filled, vfrac
