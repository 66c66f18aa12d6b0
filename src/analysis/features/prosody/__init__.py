"""Prosody features f^p = [P, ΔP, I] at 100 Hz (§2.2 of Sargin et al., ICASSP 2007).

The paper's recipe, and the choices this package makes where it is silent:

1. **Time grid.** Frame ``k`` of every stream is centred at ``t_k = k · 10 ms`` (sample
   ``round(k · sr · 0.01)``, sample ``n`` being at ``n / sr``);
   ``n_frames = floor(duration / 10 ms)``.
2. **Pitch** by the autocorrelation method, Praat's ``To Pitch (ac)`` through parselmouth, time
   step 10 ms. The sound handed to Praat is zero-padded so that Praat's own frame centres fall
   exactly on ``t_k`` (Praat centres its frame train on the signal, which would otherwise offset it
   by a duration-dependent fraction of a frame); the contour is then read at ``t_k`` by
   :func:`sample_pitch_on_grid`, which is the identity when aligned and a linear interpolation
   (nearest frame decides voicing) otherwise.
3. **Pitch floor / ceiling**: numbers, or ``"auto"`` (default): the two-pass method of De Looze &
   Hirst (2008, *Detecting changes in key and range for the automatic modelling and coding of
   intonation*, Speech Prosody): a first pass with 50–700 Hz, then
   ``floor = 0.75 · q25`` and ``ceiling = 1.5 · q75`` of the first-pass voiced F0
   (``ceiling_factor=2.5`` gives Hirst's variant for expressive speech). The first pass runs with a
   50 ms time step (``auto_time_step``): it only estimates two quartiles, which a coarse pass
   estimates nearly as well as a 10 ms one at a fraction of the cost (figures:
   ``bench/README.md``, Prosody). :data:`PITCH_PRESETS` holds usual per-voice ranges for
   manifests to refer to.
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
   below the peak) suits clean recordings, whose pauses sit far below speech, but it finds no
   pauses when the background is only ~28 dB below the peak (the styletalk andrew_* clips). The
   second term puts the threshold a fixed margin above the noise floor instead, and the larger of
   the two wins, so clean recordings are unchanged. Choice of 10th percentile + 6 dB: on the four
   styletalk clips it finds the long pauses that voicing shows (runs of ≥ 0.3 s without a voiced
   frame; figures: ``bench/README.md``, Prosody). It assumes at least ~10 % of a recording is
   pause; with fewer, the 10th percentile is quiet speech; the cap ``q99 − speech_range_db``
   (15 dB) keeps the noise-floor term from ever calling frames within 15 dB of the peak a pause
   (without it, continuous voicing without any pause, whose intensity spans only a few dB, read
   as no speech at all), and soft consonants cut below it are put back by the pause closing.
   Quieter runs shorter than ``min_pause_s`` between loud runs are closed (stop closures are not
   pauses); loud runs shorter than ``min_utterance_s`` and runs with less than ``min_voiced_s``
   of voiced frames (breaths, clicks, noise) are dropped. The rest are the active utterances
   (mask and intervals).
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

Where each step lives: the grid and the parameters in :mod:`~analysis.features.prosody.params`,
step 1's input in :mod:`~analysis.features.prosody.audio`, steps 2–3 in
:mod:`~analysis.features.prosody.pitch`, step 4 in :mod:`~analysis.features.prosody.intensity`,
step 5 in :mod:`~analysis.features.prosody.activity`, the low-pass of step 6 in
:mod:`~analysis.features.prosody.lowpass`, steps 6–8 and the whole recipe in
:mod:`~analysis.features.prosody.extract` (:func:`extract_prosody`), and over a corpus on every CPU in
:mod:`~analysis.features.prosody.batch` (:func:`extract_prosody_many`); the result
(:class:`ProsodyFeatures`, its ``.npz`` file, :func:`summarize`) in
:mod:`~analysis.features.prosody.container`, and the resampling to the gesture rate
(:func:`to_gesture_rate`, §3.1) in :mod:`~analysis.features.prosody.rate`.
"""

from __future__ import annotations

from analysis.features.prosody.activity import detect_active, intervals_from_mask, mask_runs
from analysis.features.prosody.batch import PARALLEL_MIN_AUDIO_S, extract_prosody_many
from analysis.features.prosody.container import FEATURE_NAMES, ProsodyFeatures, summarize
from analysis.features.prosody.extract import extract_prosody
from analysis.features.prosody.intensity import (INTENSITY_FLOOR_DB, INTENSITY_WINDOW_S,
                                                 KAISER_BETA, intensity_db, kaiser_window,
                                                 windowed_energy)
from analysis.features.prosody.lowpass import butter_lowpass_response, zero_phase_lowpass
from analysis.features.prosody.params import (DEFAULT_PARAMS, HOP_S, PITCH_PRESETS,
                                              PROSODY_RATE, n_frames_for)
from analysis.features.prosody.pitch import (AUTO_FIRST_PASS, auto_pitch_range,
                                             sample_pitch_on_grid, speaker_pitch_range)
from analysis.features.prosody.rate import to_gesture_rate

__all__ = [
    "PROSODY_RATE", "HOP_S", "INTENSITY_WINDOW_S", "KAISER_BETA", "INTENSITY_FLOOR_DB",
    "FEATURE_NAMES", "AUTO_FIRST_PASS", "PITCH_PRESETS", "DEFAULT_PARAMS",
    "ProsodyFeatures", "extract_prosody", "extract_prosody_many", "PARALLEL_MIN_AUDIO_S",
    "speaker_pitch_range", "auto_pitch_range",
    "to_gesture_rate", "summarize", "n_frames_for", "kaiser_window", "windowed_energy",
    "intensity_db", "sample_pitch_on_grid", "detect_active", "intervals_from_mask", "mask_runs",
    "butter_lowpass_response", "zero_phase_lowpass",
]
