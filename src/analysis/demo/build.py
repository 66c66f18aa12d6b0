"""Building the demo corpus: one recording in memory, its files, the manifest, the cache.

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
import io
import math
import os
import shutil
import tempfile
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml

from analysis.core import config
from analysis.core.errors import AnalysisWarning, ManifestError, ParameterError
from analysis.corpus.io import write_pose_csv
from analysis.demo.audio import AUDIO_SR, synthesize_speech, write_wav
from analysis.demo.patterns import (
    F0_RATE_HZ,
    POSE_FPS,
    draw_f0,
    draw_pose,
    draw_timeline,
    frame_labels,
)

__all__ = ["SMOKE_DURATION_S", "DEFAULT_DURATION_S", "GENERATOR_VERSION", "MANIFEST_NAME",
           "generate_recording", "build_demo_corpus", "default_root", "publish_folder"]

#: Length of each demo recording in smoke mode (tests, ``smoke=True`` notebooks), seconds.
SMOKE_DURATION_S = 10.0
#: Default length of each demo recording, seconds.
DEFAULT_DURATION_S = 60.0
#: Bumped whenever the generator's output changes; recorded in the manifest description.
GENERATOR_VERSION = 3
#: File name of the manifest inside a demo corpus folder.
MANIFEST_NAME = "manifest.yaml"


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
        :data:`F0_RATE_HZ`, ``segments`` (L, 3) as described in :mod:`analysis.demo`.
        ``n_samples = round(duration_s·16000)``, ``n_frames = round(duration_s·30)``,
        ``n_f0 = round(duration_s·100)``.
    """
    _check_duration(duration_s)
    lag = _check_lag(gesture_lag_frames)
    tl = draw_timeline(float(duration_s), rng, lag / POSE_FPS)
    n_frames = int(round(duration_s * POSE_FPS))
    n_f0 = int(round(duration_s * F0_RATE_HZ))
    n_samples = int(round(duration_s * AUDIO_SR))
    tframe = np.arange(n_frames) / POSE_FPS
    angles = draw_pose(tl, n_frames, rng)
    f0, f0_filled, vfrac = draw_f0(tl, n_f0, rng)
    audio = synthesize_speech(tl, n_samples, f0_filled, vfrac, rng)
    ustart = tl.bounds[tl.unit_start]
    seg_frames = np.searchsorted(tframe, ustart, "left")
    segments = np.stack([seg_frames[:-1], seg_frames[1:], tl.joint[tl.unit_start[:-1]]],
                        axis=1).astype(np.int64)
    segments[-1, 1] = n_frames
    return {
        "audio": audio,
        "angles": angles,
        "gesture": frame_labels(tl.gbounds, tl.gesture, tframe),
        "prosody": frame_labels(tl.bounds, tl.prosody, tframe),
        "joint": frame_labels(tl.bounds, tl.joint, tframe),
        "f0_hz": f0.astype(np.float64),
        "segments": segments,
    }


# ---------------------------------------------------------------------------------------------
# files
# ---------------------------------------------------------------------------------------------

def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez``-compatible, but byte-stable: fixed member order and zip timestamps."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        for name, arr in arrays.items():
            buf = io.BytesIO()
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
    """Write every recording's files and the manifest of one demo corpus into ``folder``."""
    for sub in ("audio", "pose", "labels"):
        (folder / sub).mkdir()
    ids = [f"story{i + 1}" for i in range(n_train + n_test)] + ["synth1"]
    splits = ["train"] * n_train + ["test"] * n_test + ["synth"]
    records = []
    for i, (rid, split) in enumerate(zip(ids, splits)):
        lag_kw = {"gesture_lag_frames": gesture_lag_frames} if gesture_lag_frames else {}
        rec = generate_recording(duration_s, np.random.default_rng([seed, i]), **lag_kw)
        entry: dict = {"id": rid, "split": split}
        write_wav(folder / "audio" / f"{rid}.wav", rec["audio"])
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


def publish_folder(root: Path, write: Callable[[Path], None],
                   complete: Callable[[Path], bool]) -> Path:
    """Build a folder atomically: ``write`` fills a hidden temporary sibling, renamed to ``root``.

    An interrupted build never leaves a half-written ``root``: on any error the temporary
    folder is removed. When the rename fails because another process published ``root``
    first, theirs is kept if ``complete(root)``; otherwise the error is raised.
    """
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{root.name}.building-", dir=root.parent))
    try:
        os.chmod(tmp, 0o755)                     # mkdtemp makes it private
        write(tmp)
        try:
            os.rename(tmp, root)
        except OSError:
            # someone else finished the same folder first: use theirs if it is complete
            if complete(root):
                shutil.rmtree(tmp, ignore_errors=True)
                return root
            raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return root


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
    publish_folder(root, lambda tmp: _write_corpus(tmp, seed, duration_s, int(n_train),
                                                   int(n_test), lag),
                   lambda r: r.is_dir() and _check_complete(r) is None)
    return root / MANIFEST_NAME

