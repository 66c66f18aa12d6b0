"""A model bundle written by the code before issue 19's re-floor (commit 90f618a) loads with today's
code and gives identical labels and motion.

``tests/data/model_bundle_90f618a/models`` is the bundle of a smoke demo run at that commit and
``expected.npz`` what that commit computed from it (``make_expected.py`` there, run with the old
package): the oracle is the old implementation itself, so any change of numerics, of the random
draw order or of how a bundle is read fails here. Labels and motion are compared to the bit; the
prosody features and the regression's angles to 1e-12 relative, the last bit that numpy's float64
exp and log leave to the CPU (their own SIMD code where it has AVX-512, the C library's elsewhere).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from analysis.features.prosody import extract_prosody, to_gesture_rate
from analysis.models.bundle import ModelBundle
from analysis.synthesis.beyond import regression_angles, variant_labels
from analysis.synthesis.generate import synthesize

DATA = Path(__file__).parent / "data" / "model_bundle_90f618a"


def _speech():
    spec = importlib.util.spec_from_file_location("bundle_speech", DATA / "speech.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.speech()


@pytest.fixture(scope="module")
def case():
    with np.load(DATA / "expected.npz") as z:
        expected = {k: z[k] for k in z.files}
    return ModelBundle.load(DATA / "models"), _speech(), expected


@pytest.mark.parametrize("system", ["joint_hmm", "iohmm", "random_labels"])
@pytest.mark.parametrize("method", ["sample", "mlpg"])
def test_old_bundle_synthesises_the_same_motion(case, system, method):
    bundle, audio, expected = case
    # runs="one_pass": the step-iv rule of the commit that wrote expected.npz (issue 21 made a
    # label run one or more passes of its branch; the labels are unchanged by it)
    m = synthesize(audio, bundle, rng=3, method=method, sr=16000, system=system, runs="one_pass")
    np.testing.assert_array_equal(m.gesture_labels, expected[f"{system}_{method}_labels"])
    np.testing.assert_array_equal(m.angles, expected[f"{system}_{method}_angles"])
    if f"{system}_{method}_prosody_labels" in expected:
        np.testing.assert_array_equal(m.prosody_labels, expected[f"{system}_{method}_prosody_labels"])


def test_old_bundle_step_iii_variants_give_the_same_labels_and_motion(case):
    bundle, audio, expected = case
    assert bundle.step3 is not None and set(bundle.step3.available()) >= {"joint_hmm_lag",
                                                                          "prosody_classifier"}
    m = synthesize(audio, bundle, rng=3, sr=16000)
    pf = extract_prosody(audio, sr=16000, rng=np.random.default_rng(5), **bundle.prosody_params)
    p_at_fps = to_gesture_rate(pf.features, n_frames=m.angles.shape[0], src_rate=100.0,
                               dst_rate=bundle.fps)
    # the features to 1e-12, not to the bit: numpy's float64 exp and log run their own SIMD code
    # where the CPU has AVX-512 and the C library's elsewhere, and the two differ in the last bit
    # (expected.npz was written on a box without AVX-512; on a Zen 5 box 217 of the 1080 values
    # differ, by at most 3e-14 relative); what they decide, the labels, is compared exactly
    np.testing.assert_allclose(p_at_fps, expected["prosody_at_gesture_rate"], rtol=1e-12, atol=1e-12)
    for system in ("joint_hmm_lag", "prosody_classifier"):
        np.testing.assert_array_equal(variant_labels(bundle, system, m.prosody_labels, p_at_fps),
                                      expected[f"{system}_labels"])
    np.testing.assert_allclose(regression_angles(bundle, p_at_fps, np.random.default_rng(7)),
                               expected["prosody_regression_angles"], rtol=1e-12, atol=1e-12)
