"""The bundle of trained models that synthesis consumes, saved as plain data in ``<run>/models/``.

:class:`ModelBundle` holds Λ_g, Λ_p (§3.1), Γ_gp (§3.2), the IOHMM baseline (§5) and, when
trained, the step-iii variants (:mod:`analysis.models.variants`) and the neural baseline
(:mod:`analysis.models.neural`); :mod:`analysis.synthesis` reads it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis.core.errors import ModelError
from analysis.hmm.iohmm import IOHMM
from analysis.hmm.parallel import ParallelHMM
from analysis.models.neural import NeuralProsodyModel
from analysis.models.stage1 import FPS_TOLERANCE
from analysis.models.variants import Step3Models

__all__ = ["BUNDLE_VERSION", "ModelBundle"]

BUNDLE_VERSION = 1


@dataclass
class ModelBundle:
    """Everything synthesis needs, saved as plain data in ``<run>/models/``.

    Attributes
    ----------
    lambda_g, lambda_p : ParallelHMM
        Stage-I gesture (at ``fps``) and prosody (100 Hz) models.
    gamma_gp : ParallelHMM
        Stage-II joint model, streams ``[gesture, prosody]``.
    iohmm : IOHMM or None
        The baseline.
    prosody_params : dict
        Parameters of :func:`analysis.features.prosody.extract_prosody` used in training (reused
        verbatim at synthesis so new speech is analysed the same way).
    fps : float
        Gesture frame rate: the training pose files' rate (:func:`gesture_rate`). Required (the
        default ``None`` is refused): synthesis and evaluation run at this rate, so a 25 fps corpus
        must never be synthesised at an assumed 30. When ``lambda_g`` carries the rate it was
        trained at (``fps_``, set by :func:`train_gesture_model`) the two must agree.
    mean_pose : list of 3 floats
        Mean training angles (the ``mean_pose`` control).
    label_stats : dict
        :func:`label_statistics` of the training gesture labels (the ``random_labels`` control).
    step3 : analysis.models.variants.Step3Models or None
        The step-iii variants of issue 11 (``models/step3/``), when trained.
    neural : analysis.models.neural.NeuralProsodyModel or None
        The learned baseline of issue 24 (``models/neural.npz`` + ``neural.json``: plain arrays
        and a JSON spec), when trained. A bundle saved without it loads with ``neural=None``.
    """

    lambda_g: ParallelHMM
    lambda_p: ParallelHMM
    gamma_gp: ParallelHMM
    iohmm: IOHMM | None = None
    prosody_params: dict = field(default_factory=dict)
    fps: float | None = None
    mean_pose: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    label_stats: dict = field(default_factory=dict)
    step3: object = None
    neural: object = None

    _FILES = ("lambda_g", "lambda_p", "gamma_gp", "iohmm")

    def __post_init__(self):
        if self.fps is None:
            raise ModelError("ModelBundle needs fps, the pose frame rate the models were trained "
                             "at: pass fps=analysis.models.stage1.gesture_rate(corpus.train)")
        try:
            self.fps = float(self.fps)
        except (TypeError, ValueError):
            raise ModelError(f"ModelBundle(fps={self.fps!r}): fps must be a number (Hz)") from None
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ModelError(f"ModelBundle(fps={self.fps!r}): fps must be a positive frame rate")
        trained = getattr(self.lambda_g, "fps_", None)
        if trained is not None and abs(trained - self.fps) > FPS_TOLERANCE * trained:
            raise ModelError(f"ModelBundle(fps={self.fps:g}): Λ_g was trained at {trained:g} fps; "
                             "pass the training pose files' rate")

    def save(self, directory: Path | str) -> Path:
        """Write every model (npz + json each) and ``bundle.json`` into ``directory``."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        for name in self._FILES:
            model = getattr(self, name)
            if model is not None:
                model.save(d / name)
        meta = {"version": BUNDLE_VERSION, "fps": self.fps, "mean_pose": list(map(float, self.mean_pose)),
                "prosody_params": _plain(self.prosody_params), "label_stats": self.label_stats,
                "has_iohmm": self.iohmm is not None}
        if self.step3 is not None:
            self.step3.save(d / "step3")
        if self.neural is not None:
            self.neural.save(d / "neural")
        (d / "bundle.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        return d

    @classmethod
    def load(cls, directory: Path | str) -> "ModelBundle":
        """Load a bundle written by :meth:`save`.

        Raises
        ------
        ModelError
            Missing folder or files, or a file that cannot be read (truncated or corrupt
            ``.npz``, ``.json`` that does not parse, wrong shapes): the message names the file
            and the run to retrain (:func:`_retrain_hint`), never a raw ``zipfile`` or ``json``
            traceback.
        """
        d = Path(directory)
        meta_path = d / "bundle.json"
        if not d.is_dir():
            raise ModelError(f"models directory {d} does not exist: pass the `models/` folder of "
                             "a finished run (python -m analysis run ... writes DIR/models)")
        if not meta_path.is_file():
            raise ModelError(f"{meta_path} is missing: {d} is not a complete models folder; rerun "
                             "notebooks 02 and 03 (or `python -m analysis run`)")
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
            if not isinstance(meta, dict):
                raise ValueError(f"a json {type(meta).__name__}, not an object")
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise ModelError(f"{meta_path} cannot be read ({exc}): the models folder is corrupt; "
                             f"{_retrain_hint(d)}") from None
        if meta.get("version") != BUNDLE_VERSION:
            raise ModelError(f"{meta_path} has bundle version {meta.get('version')}, this code "
                             f"reads version {BUNDLE_VERSION}: retrain with this version")
        models = {}
        for name in cls._FILES:
            if name == "iohmm" and not meta.get("has_iohmm", False):
                models[name] = None
                continue
            loader = IOHMM if name == "iohmm" else ParallelHMM
            base = d / name
            if not (base.with_suffix(".npz").is_file() or Path(str(base) + ".npz").is_file()):
                raise ModelError(f"model file {base}.npz is missing from {d}: rerun training")
            models[name] = _load_model(loader, base, d)
        step3 = None
        if (d / "step3").is_dir():
            step3 = Step3Models.load(d / "step3")
        neural = None
        if (d / "neural.json").is_file() or (d / "neural.npz").is_file():
            neural = NeuralProsodyModel.load(d / "neural")
        try:
            return cls(prosody_params=meta["prosody_params"], fps=float(meta["fps"]),
                       mean_pose=meta["mean_pose"], label_stats=meta["label_stats"],
                       step3=step3, neural=neural, **models)
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"{meta_path} lacks or garbles {exc}: the models folder is corrupt; "
                             f"{_retrain_hint(d)}") from None


def _retrain_hint(models_dir: Path) -> str:
    """How to rebuild the run that owns ``models_dir`` (its params.yaml names the corpus)."""
    run = models_dir.parent
    try:
        import yaml
        params = yaml.safe_load((run / "params.yaml").read_text(encoding="utf-8"))
    except Exception:  # no or unreadable params.yaml: a generic hint
        params = None
    if isinstance(params, dict) and params.get("manifest"):
        cmd = (f"python -m analysis run --manifest {params['manifest']} --out {run} --force"
               + (" --smoke" if params.get("smoke") else "")
               + (f" --seed {params['seed']}" if params.get("seed") is not None else ""))
        return f"retrain run {run}: `{cmd}`"
    return (f"retrain run {run} (rerun notebooks 02 and 03 into it, or "
            f"`python -m analysis run --manifest ... --out {run} --force`)")


def _load_model(loader, base: Path, models_dir: Path):
    """``loader.load(base)``, with any unreadable-file failure turned into a ModelError."""
    import zipfile

    try:
        return loader.load(base)
    except ModelError as exc:
        raise ModelError(f"{exc}; {_retrain_hint(models_dir)}") from None
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, KeyError, TypeError) as exc:
        raise ModelError(f"model file {base}.npz (or its .json) is truncated or corrupt "
                         f"({type(exc).__name__}: {exc}); {_retrain_hint(models_dir)}") from None


def _plain(obj):
    """Make numpy scalars/arrays in a params dict json-safe."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj
