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

The planted patterns are the likelihood optimum of Stage I's model, but Stage I needs a
careful initialisation or enough restarts to find them (``tests/test_demo.py`` checks the
recovery; measurements in ``bench/README.md``).

Modules
-------
:mod:`~analysis.demo.patterns`
    the planted chain, gestures and F0 (every random draw of a recording but the speech);
:mod:`~analysis.demo.audio`
    the speech synthesised from the planted F0;
:mod:`~analysis.demo.build`
    one recording in memory (:func:`generate_recording`), the corpus files, the manifest and
    the cache (:func:`build_demo_corpus`);
:mod:`~analysis.demo.stereo`
    the rendered stereo video of the speaker (:func:`build_demo_stereo`);
:mod:`~analysis.demo.resolve`
    a notebook's ``manifest`` parameter (:func:`resolve_manifest`).

The demo speaker sits on the top floors, above :mod:`analysis.corpus`, :mod:`analysis.features`
and :mod:`analysis.render`, which it uses to write and render its corpus.
"""

from __future__ import annotations

from analysis.demo.audio import AUDIO_SR
from analysis.demo.build import (
                                 DEFAULT_DURATION_S,
                                 GENERATOR_VERSION,
                                 MANIFEST_NAME,
                                 SMOKE_DURATION_S,
                                 build_demo_corpus,
                                 default_root,
                                 generate_recording,
)
from analysis.demo.patterns import (
                                 F0_RATE_HZ,
                                 GESTURE_PATTERNS,
                                 JOINT_PATTERNS,
                                 JOINT_TRANSITIONS,
                                 MIN_GESTURE_S,
                                 POSE_FPS,
                                 PROSODY_PATTERNS,
                                 JointPattern,
)
from analysis.demo.resolve import resolve_manifest
from analysis.demo.stereo import (
                                 STEREO_BASELINE_M,
                                 STEREO_DIR,
                                 STEREO_SIZE,
                                 build_demo_stereo,
                                 stereo_cameras,
                                 write_video,
)

__all__ = [
    "SMOKE_DURATION_S", "DEFAULT_DURATION_S", "GESTURE_PATTERNS", "PROSODY_PATTERNS",
    "JointPattern", "JOINT_PATTERNS", "JOINT_TRANSITIONS", "GENERATOR_VERSION",
    "AUDIO_SR", "POSE_FPS", "F0_RATE_HZ", "MIN_GESTURE_S", "MANIFEST_NAME",
    "build_demo_stereo", "stereo_cameras", "STEREO_BASELINE_M", "STEREO_SIZE", "STEREO_DIR",
    "write_video", "build_demo_corpus", "resolve_manifest", "generate_recording", "default_root",
]

