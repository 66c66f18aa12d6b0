"""Stage I and Stage II of §3 over a corpus, and the bundle of trained models.

This module glues features to HMMs; the notebooks ``02_stage1_patterns`` and ``03_stage2_joint``
are thin stories over it, and :mod:`analysis.synthesis.generate` consumes its :class:`ModelBundle`.

Stage I (§3.1)
    Λ_g: gesture parallel HMM, M = 5 branches × N = 10 states, Gaussian emissions over
    f^g = [θ, φ, ψ, Δθ, Δφ, Δψ] at the pose frame rate (30 fps in the paper; always the rate read
    from the pose files, :func:`gesture_rate`); Λ_p: prosody parallel HMM, M = 5 × N = 5, over
    f^p = [P, ΔP, I] at 100 Hz. Each stream's Viterbi segmentation gives frame labels (eq. 6); the
    prosody labels are then brought to that frame rate (:func:`analysis.features.prosody.to_gesture_rate`,
    nearest 100 Hz frame to each video instant).
Stage II (§3.2)
    Γ_gp: discrete two-stream parallel HMM, M = 6 branches × N = 4 states, over the joint label
    stream ℓ^gp_k = [ℓ^g_k, ℓ^p_k], stream weights κ_g = κ_p = 1 (eq. 8).
Baseline (§5)
    IOHMM with 24 fully connected states mapping prosody labels to gesture labels.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from .errors import ModelError
from .features.gesture import gesture_features
from .features.prosody import to_gesture_rate
from .hmm.iohmm import IOHMM
from .hmm.parallel import ParallelHMM
from .labels import runs_to_segments

__all__ = [
    "GESTURE_DEFAULTS", "PROSODY_DEFAULTS", "JOINT_DEFAULTS", "IOHMM_DEFAULTS",
    "gesture_rate", "train_gesture_model", "train_prosody_model", "prosody_labels_at_gesture_rate",
    "joint_label_stream", "train_joint_model", "train_iohmm", "label_statistics", "ModelBundle",
]

#: Λ_g of §3.1 / §5: 5 branches of 10 states (minimum gesture ≈ 1/3 s at 30 fps).
GESTURE_DEFAULTS = dict(n_branches=5, n_states=10, covariance="full")
#: Λ_p of §3.1 / §5: 5 branches of 5 states.
PROSODY_DEFAULTS = dict(n_branches=5, n_states=5, covariance="full")
#: Γ_gp of §3.2: 6 branches of 4 states, κ_g = κ_p = 1.
JOINT_DEFAULTS = dict(n_branches=6, n_states=4)
#: IOHMM baseline of §5: 24 fully connected states.
IOHMM_DEFAULTS = dict(n_states=24)

BUNDLE_VERSION = 1


def _fit_kwargs(n_init: int, max_iter: int, tol: float, random_state, backend: str | None) -> dict:
    kw = dict(n_init=n_init, max_iter=max_iter, tol=tol, random_state=random_state)
    if backend is not None:
        kw["backend"] = backend
    return kw


#: Largest relative difference between two recordings' pose frame rates that still counts as one
#: rate (29.97 vs 30 fps differ by 0.1 %; 25 vs 30 fps by 17 %).
FPS_TOLERANCE = 2e-3


def _one_rate(rates: Sequence[float], names: Sequence[str], what: str) -> float:
    """The common frame rate of ``rates`` (their median), or ModelError listing them."""
    r = np.asarray([float(v) for v in rates], dtype=np.float64)
    if r.size == 0:
        raise ModelError(f"{what}: no recordings, so no frame rate")
    if not np.all(np.isfinite(r) & (r > 0)):
        bad = [f"{n}: {v!r}" for n, v in zip(names, rates) if not (np.isfinite(v) and v > 0)]
        raise ModelError(f"{what}: frame rates must be positive numbers (fps), got {', '.join(bad)}")
    ref = float(np.median(r))
    if np.any(np.abs(r - ref) > FPS_TOLERANCE * ref):
        listing = ", ".join(f"{n} {v:g} fps" for n, v in zip(names, r))
        raise ModelError(f"{what}: the pose files have different frame rates ({listing}); Λ_g's "
                         "states, its Δ features and every label stream count frames, so one "
                         "model needs one rate: resample the pose files to one rate (e.g. linear "
                         "interpolation of the angles onto k / fps) before training")
    return ref


def gesture_rate(recordings) -> float:
    """The one pose frame rate (fps) of ``recordings`` (:class:`~analysis.corpus.manifest.Recording`).

    Read from each pose file's ``time`` column (``Recording.pose_fps``), never assumed: a 25 fps
    corpus is trained, labelled and synthesised at 25 fps. Rates within :data:`FPS_TOLERANCE`
    (relative) count as one, and their median is returned.

    Raises
    ------
    ModelError
        A recording without pose, or recordings at different rates (each named with its rate).
    """
    recs = list(recordings)
    missing = [r.id for r in recs if r.pose_fps is None]
    if missing:
        raise ModelError(f"recordings {missing} have no pose, so no gesture frame rate: pass only "
                         "recordings with a pose (train/test)")
    return _one_rate([r.pose_fps for r in recs], [r.id for r in recs], "gesture frame rate")


def train_gesture_model(angles: Sequence[np.ndarray], *, fps: float | Sequence[float],
                        n_branches: int = 5, n_states: int = 10,
                        covariance: str = "full", n_init: int = 3, max_iter: int = 50,
                        tol: float = 1e-4, random_state=0, backend: str | None = None
                        ) -> ParallelHMM:
    """Fit Λ_g on the training recordings' Euler angles.

    Parameters
    ----------
    angles : list of ndarray, shape (n_frames, 3), degrees [pitch, yaw, roll]
        Relative to the speaker's neutral pose (the pose csv convention of the manifests).
    fps : float, or one float per recording
        The pose frame rate, as read from the pose files (:func:`gesture_rate`); required, never
        assumed to be the paper's 30 fps. Several rates must agree (within
        :data:`FPS_TOLERANCE`). The HMM itself counts frames: the Δ features are per frame and a
        branch of N states lasts at least N frames, i.e. N / fps seconds (the paper's N = 10 at
        30 fps is 1/3 s; kept as given at other rates, e.g. 0.4 s at 25 fps, so that the same
        parameters mean the same model). The rate is stored on the model as ``fps_`` so that
        :class:`ModelBundle` can check that the bundle's rate is the one Λ_g was trained at.

    Raises
    ------
    ModelError
        ``fps`` missing, not positive, of another length than ``angles``, or rates that differ.
    """
    angles = list(angles)
    rates = [fps] * len(angles) if np.ndim(fps) == 0 else list(fps)
    if len(rates) != len(angles):
        raise ModelError(f"train_gesture_model: fps has {len(rates)} rates for {len(angles)} "
                         "recordings: pass one rate, or one per recording")
    rate = _one_rate(rates, [f"recording {i}" for i in range(len(rates))],
                     "train_gesture_model(fps=...)")
    feats = [gesture_features(a) for a in angles]
    model = ParallelHMM(n_branches, n_states, emission="gaussian", covariance=covariance,
                        **_fit_kwargs(n_init, max_iter, tol, random_state, backend))
    model = model.fit(feats)
    model.fps_ = rate
    return model


def train_prosody_model(features: Sequence[np.ndarray], *, n_branches: int = 5, n_states: int = 5,
                        covariance: str = "full", n_init: int = 3, max_iter: int = 50,
                        tol: float = 1e-4, random_state=0, backend: str | None = None
                        ) -> ParallelHMM:
    """Fit Λ_p on the training recordings' prosody features f^p (n_frames, 3) at 100 Hz."""
    model = ParallelHMM(n_branches, n_states, emission="gaussian", covariance=covariance,
                        **_fit_kwargs(n_init, max_iter, tol, random_state, backend))
    return model.fit(list(features))


def prosody_labels_at_gesture_rate(lambda_p: ParallelHMM, features: np.ndarray, n_frames: int,
                                   prosody_rate: float = 100.0, *, fps: float) -> np.ndarray:
    """ℓ^p (eq. 6 on Λ_p's Viterbi path) brought from 100 Hz to ``n_frames`` video frames.

    ``fps`` is the pose frame rate (required: :func:`gesture_rate`, or ``ModelBundle.fps``);
    video frame k takes the 100 Hz label nearest to ``k / fps``.
    """
    labels = lambda_p.branch_labels(features)
    return np.asarray(to_gesture_rate(labels, n_frames=n_frames, src_rate=prosody_rate,
                                      dst_rate=fps, kind="labels"), dtype=np.int64)


def joint_label_stream(gesture_labels: np.ndarray, prosody_labels: np.ndarray) -> np.ndarray:
    """ℓ^gp_k = [ℓ^g_k, ℓ^p_k] as an int array (n_frames, 2) (§3.2)."""
    g = np.asarray(gesture_labels, dtype=np.int64)
    p = np.asarray(prosody_labels, dtype=np.int64)
    if g.shape != p.shape or g.ndim != 1:
        raise ModelError(f"gesture and prosody label streams must be 1-D and equally long, got "
                         f"{g.shape} and {p.shape}: bring prosody labels to the gesture rate first")
    return np.stack([g, p], axis=1)


def train_joint_model(joint_streams: Sequence[np.ndarray], *, n_gesture: int, n_prosody: int,
                      n_branches: int = 6, n_states: int = 4, stream_weights=(1.0, 1.0),
                      n_init: int = 3, max_iter: int = 100, tol: float = 1e-4, random_state=0,
                      backend: str | None = None) -> ParallelHMM:
    """Fit Γ_gp, the discrete two-stream parallel HMM of §3.2, on ℓ^gp streams (n_frames, 2)."""
    model = ParallelHMM(n_branches, n_states, emission="categorical",
                        n_symbols=[n_gesture, n_prosody], stream_weights=list(stream_weights),
                        **_fit_kwargs(n_init, max_iter, tol, random_state, backend))
    return model.fit(list(joint_streams))


def train_iohmm(prosody_labels: Sequence[np.ndarray], gesture_labels: Sequence[np.ndarray], *,
                n_prosody: int, n_gesture: int, n_states: int = 24, n_init: int = 3,
                max_iter: int = 100, tol: float = 1e-4, random_state=0) -> IOHMM:
    """Fit the IOHMM baseline of §5: prosody labels in, gesture labels out (30 fps)."""
    model = IOHMM(n_states=n_states, n_inputs=n_prosody, n_outputs=n_gesture, n_init=n_init,
                  max_iter=max_iter, tol=tol, random_state=random_state)
    return model.fit(list(prosody_labels), list(gesture_labels))


def label_statistics(gesture_labels: Sequence[np.ndarray], n_labels: int) -> dict:
    """Segment statistics of the training gesture labels, for the ``random_labels`` control.

    Returns
    -------
    dict
        ``first`` (n_labels,) first-segment label frequencies, ``transitions`` (n_labels, n_labels)
        segment-to-segment label transition frequencies (row-normalised, additive smoothing 0.5),
        ``durations`` — per label the list of observed segment lengths in frames.
    """
    first = np.full(n_labels, 0.5)
    trans = np.full((n_labels, n_labels), 0.5)
    np.fill_diagonal(trans, 0.0)  # consecutive segments have different labels by construction
    durations: list[list[int]] = [[] for _ in range(n_labels)]
    for lab in gesture_labels:
        segs = runs_to_segments(lab)
        if not segs:
            continue
        first[segs[0][2]] += 1
        for (a, b, m) in segs:
            durations[m].append(int(b - a))
        for (_, _, m1), (_, _, m2) in zip(segs[:-1], segs[1:]):
            trans[m1, m2] += 1
    all_d = [d for ds in durations for d in ds] or [30]
    durations = [ds or list(all_d) for ds in durations]
    return {"first": (first / first.sum()).tolist(),
            "transitions": (trans / trans.sum(axis=1, keepdims=True)).tolist(),
            "durations": durations}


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
    step3 : analysis.step3.Step3Models or None
        The step-iii variants of issue 11 (``models/step3/``), when trained.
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

    _FILES = ("lambda_g", "lambda_p", "gamma_gp", "iohmm")

    def __post_init__(self):
        if self.fps is None:
            raise ModelError("ModelBundle needs fps, the pose frame rate the models were trained "
                             "at: pass fps=stages.gesture_rate(corpus.train)")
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
            from .step3 import Step3Models  # same layer; imported lazily (it imports stages)
            step3 = Step3Models.load(d / "step3")
        try:
            return cls(prosody_params=meta["prosody_params"], fps=float(meta["fps"]),
                       mean_pose=meta["mean_pose"], label_stats=meta["label_stats"],
                       step3=step3, **models)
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
