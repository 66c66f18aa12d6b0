"""Write expected.npz beside models/: what the code at commit 90f618a (before issue 19's re-floor)
computes from this bundle, so that tests/test_bundle_compat_refloor.py can check today's code
against it.

``models/`` is the bundle of ``analysis run --manifest demo --smoke --seed 0`` at 90f618a. Run this
script with that commit's package on the path (``PYTHONPATH=<checkout of 90f618a>/src``); it uses
only names that exist at that commit.
"""

import sys
from pathlib import Path

import numpy as np

from analysis.features.prosody import extract_prosody, to_gesture_rate
from analysis.stages import ModelBundle
from analysis.synthesis.generate import synthesize
from analysis.synthesis.variants import regression_angles, variant_labels

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from speech import speech  # noqa: E402


def main() -> None:
    bundle = ModelBundle.load(HERE / "models")
    audio = speech()
    out = {}
    for system in ("joint_hmm", "iohmm", "random_labels"):
        for method in ("sample", "mlpg"):
            m = synthesize(audio, bundle, rng=3, method=method, sr=16000, system=system)
            out[f"{system}_{method}_angles"] = m.angles
            out[f"{system}_{method}_labels"] = m.gesture_labels
            if m.prosody_labels is not None:
                out[f"{system}_{method}_prosody_labels"] = m.prosody_labels
    m = synthesize(audio, bundle, rng=3, sr=16000)

    pf = extract_prosody(audio, sr=16000, rng=np.random.default_rng(5), **bundle.prosody_params)
    p30 = to_gesture_rate(pf.features, n_frames=m.angles.shape[0], src_rate=100.0, dst_rate=bundle.fps)
    out["prosody_at_gesture_rate"] = p30
    for system in ("joint_hmm_lag", "prosody_classifier"):
        out[f"{system}_labels"] = variant_labels(bundle, system, m.prosody_labels, p30)
    out["prosody_regression_angles"] = regression_angles(bundle, p30, np.random.default_rng(7))
    np.savez(HERE / "expected.npz", **out)


if __name__ == "__main__":
    main()
