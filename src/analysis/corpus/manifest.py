"""Corpus manifests: one speaker's recordings, described in YAML and validated up front.

The format (documented for users in ``data_manifests/README.md``)::

    name: my-speaker
    description: free text                 # optional
    license: free text (shown in every run's report)
    recordings:
      - id: story1
        split: train            # train | test | synth (synth: audio only, new speech)
        audio: audio/story1.wav # a path, or {path: ..., sha256: ...}
        pose:                   # required for train/test, optional for synth
          path: pose/story1.csv
          format: csv           # or openface, bvh, smplx-npz, deep3dface-mat, stereo-video
          sha256: <optional>    # (+ the format's options: analysis.corpus.formats)
        labels: labels/story1.npz   # optional ground truth, a path or {path, sha256}

:func:`load_manifest` checks everything it can without decoding audio (files
exist, checksums, wav headers, pose files in full, durations) and raises one
:class:`~analysis.core.errors.ManifestError` listing every problem, so a bad corpus
fails before any work starts. The paper's corpus (§5) is one speaker, three
train and one test recording.
"""

from __future__ import annotations

import hashlib
import os
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from analysis.corpus import formats as pformats
from analysis.corpus import io as cio
from analysis.core.errors import AnalysisError, ManifestError

#: Allowed values of ``split``.
SPLITS = ("train", "test", "synth")
#: Built-in values of ``pose.format`` (readers in :mod:`analysis.corpus.formats`; validation
#: asks the registry, so formats registered later are accepted too).
POSE_FORMATS = pformats.pose_formats()
#: Largest allowed difference between pose and audio durations (seconds).
MAX_DURATION_MISMATCH_S = 1.0

TOP_KEYS = {"name": True, "description": False, "license": True, "recordings": True}
RECORDING_KEYS = ("id", "split", "audio", "pose", "labels")
FILE_KEYS = ("path", "sha256")
#: ``pose`` keys: the file, then every format's options (each format checks its own).
POSE_KEYS = ("path", "format", "sha256") + pformats.option_keys()

_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
_SHA_RE = re.compile(r"^[0-9a-fA-F]{64}$")


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file's bytes (same as ``sha256sum``)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


@dataclass(eq=False)
class Recording:
    """One recording of a corpus: audio, head pose, optional ground-truth labels.

    Attributes
    ----------
    id : str
    split : {"train", "test", "synth"}
    audio_path : Path
    audio_sha256 : str or None
        Lower-case hex, as given in the manifest (verified by :func:`load_manifest`).
    pose_path : Path or None
    pose_format : str or None
        One of :data:`POSE_FORMATS`.
    pose_sha256 : str or None
    labels_path : Path or None
        ``.npz`` of planted / ground-truth frame labels (the demo speaker writes them).
    labels_sha256 : str or None
    audio_info : WavInfo
        The wav header (native rate, channels, frames).
    pose_n_frames : int or None
    pose_fps : float or None
    notes : list of str
        Facts recorded while loading (mixed down, resampled, clipped).
    manifest_path : Path
    pose_options : dict
        The format's options given in the manifest's pose entry (e.g. ``joint`` for bvh).
    """

    id: str
    split: str
    audio_path: Path
    audio_sha256: str | None
    pose_path: Path | None
    pose_format: str | None
    pose_sha256: str | None
    labels_path: Path | None
    labels_sha256: str | None
    audio_info: cio.WavInfo
    pose_n_frames: int | None
    pose_fps: float | None
    manifest_path: Path
    notes: list[str] = field(default_factory=list)
    pose_options: dict[str, Any] = field(default_factory=dict)

    @property
    def sample_rate(self) -> int:
        """Rate of :meth:`load_audio`'s output, always 16000 Hz."""
        return cio.TARGET_SR

    @property
    def duration(self) -> float:
        """Audio duration in seconds (from the wav header)."""
        return self.audio_info.duration

    @property
    def pose_duration(self) -> float | None:
        """Pose duration in seconds, ``n_frames / fps`` (each frame covers 1/fps)."""
        if self.pose_n_frames is None:
            return None
        return self.pose_n_frames / self.pose_fps

    def _note(self, notes: list[str]) -> None:
        for n in notes:
            if n not in self.notes:
                self.notes.append(n)

    def load_audio(self) -> tuple[np.ndarray, int]:
        """Decode the audio.

        Returns
        -------
        audio : ndarray, shape (n_samples,), float64 in [-1, 1]
            Mono (channel mean), resampled to 16 kHz if needed; see :func:`read_wav`.
        sr : int
            16000.
        """
        try:
            x, sr, notes = cio.read_wav(self.audio_path, target_sr=cio.TARGET_SR)
        except AnalysisError as exc:
            raise ManifestError(f"{self.manifest_path}: recording {self.id!r}: {exc}") from exc
        self._note(notes)
        return x, sr

    def load_pose(self) -> tuple[np.ndarray, float]:
        """Read the head pose.

        Returns
        -------
        angles : ndarray, shape (n_frames, 3), float64, degrees
            [pitch, yaw, roll] = rotations about x (nod), y (shake), z (tilt).
        fps : float
            Frame rate read from the file (or the format's default / manifest ``fps``).

        Notes
        -----
        Any format other than ``csv`` is converted by its reader in
        :mod:`analysis.corpus.formats`; failed frames it filled are reported in ``notes``.

        Raises
        ------
        ManifestError
            If the recording has no pose (``split: synth`` without one).
        """
        if self.pose_path is None:
            raise ManifestError(f"{self.manifest_path}: recording {self.id!r} "
                                f"(split {self.split}) has no pose; add a pose: entry "
                                "or do not ask for its pose")
        try:
            data = pformats.read_pose(self.pose_path, self.pose_format, **self.pose_options)
        except AnalysisError as exc:
            raise ManifestError(f"{self.manifest_path}: recording {self.id!r}: {exc}") from exc
        self._note(data.notes)
        return data.angles, data.fps

    def load_labels(self) -> dict[str, np.ndarray] | None:
        """Ground-truth labels from the ``.npz`` at :attr:`labels_path`, or None if absent.

        Loaded with ``allow_pickle=False``: plain arrays only.
        """
        if self.labels_path is None:
            return None
        try:
            with np.load(self.labels_path, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            raise ManifestError(f"{self.manifest_path}: recording {self.id!r}: labels file "
                                f"{self.labels_path} is not a readable npz ({exc}); "
                                "regenerate it") from exc


@dataclass(eq=False)
class Corpus:
    """A validated manifest: one speaker's recordings.

    Attributes
    ----------
    name, description, license : str
    path : Path
        The manifest file (absolute).
    recordings : list of Recording
        In manifest order.
    """

    name: str
    description: str
    license: str
    path: Path
    recordings: list[Recording]

    @property
    def root(self) -> Path:
        """Folder of the manifest; relative paths resolve against it."""
        return self.path.parent

    @property
    def ids(self) -> list[str]:
        return [r.id for r in self.recordings]

    def split(self, name: str) -> list[Recording]:
        """Recordings of split ``name`` in manifest order."""
        if name not in SPLITS:
            raise ManifestError(f"unknown split {name!r}; use one of {', '.join(SPLITS)}")
        return [r for r in self.recordings if r.split == name]

    @property
    def train(self) -> list[Recording]:
        return self.split("train")

    @property
    def test(self) -> list[Recording]:
        return self.split("test")

    @property
    def synth(self) -> list[Recording]:
        return self.split("synth")

    def __getitem__(self, rec_id: str) -> Recording:
        for r in self.recordings:
            if r.id == rec_id:
                return r
        raise ManifestError(f"{self.path}: no recording with id {rec_id!r}; "
                            f"the ids are {', '.join(self.ids)}")

    def __iter__(self) -> Iterator[Recording]:
        return iter(self.recordings)

    def __len__(self) -> int:
        return len(self.recordings)

    def __repr__(self) -> str:
        return (f"Corpus({self.name!r}, {len(self.train)} train, {len(self.test)} test, "
                f"{len(self.synth)} synth, path={str(self.path)!r})")


class _Problems:
    """Collects validation problems so that one error lists all of them."""

    def __init__(self, manifest: Path):
        self.manifest = manifest
        self.items: list[str] = []

    def add(self, where: str | None, msg: str) -> None:
        self.items.append(f"recording {where!r}: {msg}" if where else msg)

    def raise_if_any(self) -> None:
        if not self.items:
            return
        if len(self.items) == 1:
            raise ManifestError(f"manifest {self.manifest}: {self.items[0]}")
        body = "\n".join(f"  - {m}" for m in self.items)
        raise ManifestError(f"manifest {self.manifest} has {len(self.items)} problems:\n{body}")


def load_manifest(path: str | os.PathLike) -> Corpus:
    """Load and validate a corpus manifest.

    Parameters
    ----------
    path : str or Path
        A YAML manifest (format in the module docstring and ``data_manifests/README.md``).

    Returns
    -------
    Corpus

    Raises
    ------
    ManifestError
        One error listing every problem found, each naming the recording and the
        fix: YAML that does not parse or is not a mapping; unknown, missing or
        ill-typed keys; bad or duplicate ids; unknown split or pose format; missing
        files; sha256 mismatch (expected and actual); unreadable or empty wav; pose
        csv with a wrong header, NaN, non-monotonic time or non-constant rate (other pose
        formats: whatever their reader in :mod:`analysis.corpus.formats` rejects); pose
        missing for a train/test recording; pose and audio durations differing by
        more than 1 s; a pose ``time`` column that does not start at 0 (see
        :func:`analysis.corpus.io.check_pose_start`); a truncated wav (header longer than its
        data); a test recording whose audio or pose is the same file, or has the same sha256, as
        a train recording's; no train or no test recording.

    Notes
    -----
    Choices: ``license`` is required (write ``license: unknown`` if need be),
    ``description`` is optional; ids must match ``[A-Za-z0-9][A-Za-z0-9._-]*``
    (they name output files); ``pose`` may be a bare path, whose format is then
    inferred from a ``.csv`` suffix; a synth recording may have a pose (it is
    then validated like any other). Audio is checked from its header only;
    decoding waits for :meth:`Recording.load_audio`. Stereo or non-16 kHz audio
    is accepted, and that fact goes into the recording's ``notes`` now.
    """
    import yaml

    mpath = Path(path).expanduser().resolve()
    if not mpath.is_file():
        what = "is a folder, not a file" if mpath.is_dir() else "does not exist"
        raise ManifestError(f"manifest {mpath} {what}; pass the path of a corpus .yaml "
                            "(see data_manifests/README.md)")
    try:
        doc = yaml.safe_load(mpath.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ManifestError(f"manifest {mpath} is not valid YAML{where}: "
                            f"{getattr(exc, 'problem', None) or exc}; fix the syntax "
                            "(indentation, quotes)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(f"cannot read manifest {mpath}: {exc}") from exc
    if not isinstance(doc, dict):
        raise ManifestError(f"manifest {mpath} must be a YAML mapping with keys "
                            f"{', '.join(TOP_KEYS)}; got {type(doc).__name__}")

    problems = _Problems(mpath)
    root = mpath.parent
    unknown = [k for k in doc if k not in TOP_KEYS]
    if unknown:
        problems.add(None, f"unknown top-level key(s) {', '.join(map(repr, unknown))}; "
                           f"allowed keys are {', '.join(TOP_KEYS)}")
    for key, required in TOP_KEYS.items():
        if key == "recordings":
            continue
        if key not in doc:
            if required:
                problems.add(None, f"missing top-level key {key!r}"
                             + ("; write `license: unknown` if you do not know it"
                                if key == "license" else ""))
        elif not isinstance(doc[key], str) or (required and not doc[key].strip()):
            problems.add(None, f"{key!r} must be a non-empty string, got {doc[key]!r}")
    raw_recs = doc.get("recordings")
    if not isinstance(raw_recs, list) or not raw_recs:
        problems.add(None, "'recordings' must be a non-empty list of recordings "
                           "(each with id, split, audio, pose)")
        problems.raise_if_any()

    recordings: list[Recording] = []
    seen: dict[str, int] = {}
    for i, raw in enumerate(raw_recs):
        rec = _parse_recording(raw, i, root, mpath, problems, seen)
        if rec is not None:
            recordings.append(rec)

    _check_train_test_overlap(recordings, problems)

    # Count declared splits, valid or not otherwise, so that one broken recording
    # does not also produce a spurious "no train recording".
    splits = {r.get("split") for r in raw_recs if isinstance(r, dict)}
    for need in ("train", "test"):
        if need not in splits:
            problems.add(None, f"no recording has split: {need}; a corpus needs at least one "
                               f"train and one test recording (synth is audio only)")
    problems.raise_if_any()
    return Corpus(name=doc["name"].strip(), description=str(doc.get("description", "")),
                  license=doc["license"].strip(), path=mpath, recordings=recordings)


def _check_train_test_overlap(recordings: list[Recording], problems: _Problems) -> None:
    """A test recording must not reuse a training recording's audio or pose.

    Two recordings under different ids whose audio (or pose) is the same file, or has the same
    sha256, are one recording counted twice: with one in train and one in test the held-out
    score measures memorisation. Such a pair is a problem; duplicates within one split are left
    alone (they only weight that recording twice). Files are compared by resolved path and by
    sha256 (the manifest's, already verified, else computed here: one read of each train/test
    file).
    """
    digests: dict[Path, str | None] = {}

    def digest(path: Path, given: str | None) -> str | None:
        if path not in digests:
            try:
                digests[path] = given or sha256_file(path)
            except OSError:
                digests[path] = None
        return digests[path]

    seen: dict[tuple[str, str], Recording] = {}
    for rec in [r for r in recordings if r.split == "train"] + \
            [r for r in recordings if r.split == "test"]:
        for what, path, given in (("audio", rec.audio_path, rec.audio_sha256),
                                  ("pose", rec.pose_path, rec.pose_sha256)):
            if path is None:
                continue
            for key in {str(path), digest(path, given)} - {None}:
                other = seen.setdefault((what, key), rec)
                if other.split == "train" and rec.split == "test":
                    same = ("is the same file" if _path_of(other, what) == path
                            else f"has the same sha256 as {_path_of(other, what)}")
                    problems.add(rec.id, f"test recording's {what} {path} {same}, the {what} of "
                                         f"train recording {other.id!r}: a test recording must "
                                         "be unseen speech and motion; remove one of them or "
                                         "put both in the same split")
                    break


def _path_of(rec: Recording, what: str) -> Path | None:
    return rec.audio_path if what == "audio" else rec.pose_path


def _file_entry(value: Any, what: str, allowed: tuple[str, ...], rid: str,
                problems: _Problems) -> dict | None:
    """Normalise ``audio``/``pose``/``labels`` (a path, or a mapping) to a dict."""
    if isinstance(value, (str, os.PathLike)):
        return {"path": str(value)}
    if isinstance(value, dict):
        bad = [k for k in value if k not in allowed]
        if bad:
            problems.add(rid, f"unknown key(s) {', '.join(map(repr, bad))} in {what}; "
                              f"allowed keys are {', '.join(allowed)}")
            return None
        if not isinstance(value.get("path"), str) or not value["path"].strip():
            problems.add(rid, f"{what} needs a 'path' (a string), got {value.get('path')!r}")
            return None
        sha = value.get("sha256")
        if sha is not None and (not isinstance(sha, str) or not _SHA_RE.match(sha)):
            problems.add(rid, f"{what}.sha256 must be 64 hex digits (the output of "
                              f"`sha256sum FILE`), got {sha!r}; quote it in the YAML")
            return None
        return dict(value)
    problems.add(rid, f"{what} must be a path or a mapping with {', '.join(allowed)}, "
                      f"got {value!r}")
    return None


def _resolve(root: Path, p: str) -> Path:
    q = Path(p).expanduser()
    return (q if q.is_absolute() else root / q).resolve()


def _check_file(path: Path, sha: str | None, what: str, rid: str,
                problems: _Problems) -> bool:
    if not path.is_file():
        problems.add(rid, f"{what} file {path} does not exist; fix the path (relative paths "
                          "resolve against the manifest's folder) or add the file")
        return False
    if sha is not None:
        try:
            actual = sha256_file(path)
        except OSError as exc:
            problems.add(rid, f"cannot read {what} file {path} to check its sha256: {exc}; "
                              "check its permissions")
            return False
        if actual != sha.lower():
            problems.add(rid, f"{what} file {path} has sha256 {actual}, but the manifest "
                              f"expects {sha.lower()}; the file changed or is the wrong one: "
                              "restore it, or update the checksum if the change is intended")
            return False
    return True


def _parse_recording(raw: Any, index: int, root: Path, mpath: Path, problems: _Problems,
                     seen: dict[str, int]) -> Recording | None:
    if not isinstance(raw, dict):
        problems.add(None, f"recordings[{index}] must be a mapping with keys "
                           f"{', '.join(RECORDING_KEYS)}, got {raw!r}")
        return None
    rid = raw.get("id")
    if not isinstance(rid, str) or not _ID_RE.match(rid):
        problems.add(None, f"recordings[{index}] has id {rid!r}; ids must be strings of "
                           "letters, digits, '.', '_', '-' (quote numbers: id: '001')")
        return None
    if rid in seen:
        problems.add(rid, f"duplicate id (recordings[{seen[rid]}] and recordings[{index}]); "
                          "ids must be unique, rename one")
        return None
    seen[rid] = index
    n0 = len(problems.items)

    unknown = [k for k in raw if k not in RECORDING_KEYS]
    if unknown:
        problems.add(rid, f"unknown key(s) {', '.join(map(repr, unknown))}; allowed keys are "
                          f"{', '.join(RECORDING_KEYS)}")
    split = raw.get("split")
    if split not in SPLITS:
        problems.add(rid, f"unknown split {split!r}; use one of {', '.join(SPLITS)}")

    # audio: required, header only
    info = None
    audio = _file_entry(raw.get("audio"), "audio", FILE_KEYS, rid, problems) \
        if "audio" in raw else None
    if "audio" not in raw:
        problems.add(rid, "missing 'audio'; give the path of its wav file")
    audio_path = _resolve(root, audio["path"]) if audio else None
    notes: list[str] = []
    if audio and _check_file(audio_path, audio.get("sha256"), "audio", rid, problems):
        try:
            info = cio.wav_info(audio_path)
        except AnalysisError as exc:
            problems.add(rid, str(exc))
        else:
            if info.n_frames == 0:
                problems.add(rid, f"audio file {audio_path} is empty (0 samples); replace it "
                                  "with the recording")
                info = None
            else:
                # Known from the header already; load_audio() does the conversion.
                if info.n_channels > 1:
                    notes.append(cio.mixdown_note(audio_path, info.n_channels))
                if info.sample_rate != cio.TARGET_SR:
                    notes.append(cio.resample_note(audio_path, info.sample_rate,
                                                   cio.TARGET_SR))

    # pose: required for train/test
    pose, pose_path, pose_format, n_frames, fps = None, None, None, None, None
    pose_options: dict[str, Any] = {}
    if raw.get("pose") is None:
        if split in ("train", "test"):
            problems.add(rid, f"split {split} needs a pose (pose: {{path: ..., format: csv}}); "
                              "only synth recordings may omit it")
    else:
        raw_pose = raw["pose"]
        if isinstance(raw_pose, dict) and "left" in raw_pose and "path" not in raw_pose:
            raw_pose = {("path" if k == "left" else k): v for k, v in raw_pose.items()}
        pose_keys = ("path", "format", "sha256") + pformats.option_keys()
        pose = _file_entry(raw_pose, "pose", pose_keys, rid, problems)
    if pose:
        pose_path = _resolve(root, pose["path"])
        pose_format = pose.get("format")
        if pose_format is None:
            pose_format = pformats.infer_format(pose_path)
        pose_options = {k: v for k, v in pose.items() if k not in ("path", "format", "sha256")}
        if pose_format in pformats.FORMATS:
            for k in pformats.FORMATS[pose_format].path_options:
                if isinstance(pose_options.get(k), str):
                    pose_options[k] = str(_resolve(root, pose_options[k]))
        else:
            problems.add(rid, f"unknown pose format {pose_format!r}; supported formats: "
                              f"{', '.join(pformats.FORMATS)} (write format: csv)")
        if pose_format in pformats.FORMATS and _check_file(pose_path, pose.get("sha256"),
                                                           "pose", rid, problems):
            try:
                n_frames, fps, pnotes = pformats.probe_pose(pose_path, pose_format,
                                                            **pose_options)
            except AnalysisError as exc:
                problems.add(rid, str(exc))
            else:
                notes.extend(pnotes)

    # labels: optional
    labels = None
    if raw.get("labels") is not None:
        labels = _file_entry(raw["labels"], "labels", FILE_KEYS, rid, problems)
    labels_path = _resolve(root, labels["path"]) if labels else None
    if labels and _check_file(labels_path, labels.get("sha256"), "labels", rid, problems):
        if not zipfile.is_zipfile(labels_path):
            problems.add(rid, f"labels file {labels_path} is not an .npz archive; write it "
                              "with numpy.savez")

    if info is not None and n_frames is not None:
        pose_dur = n_frames / fps
        if abs(pose_dur - info.duration) > MAX_DURATION_MISMATCH_S:
            problems.add(rid, f"pose lasts {pose_dur:.2f} s ({n_frames} frames at {fps:g} fps) "
                              f"but audio lasts {info.duration:.2f} s; they differ by more than "
                              f"{MAX_DURATION_MISMATCH_S:g} s: cut both to the same span "
                              "(wrong file pairing or frame rate?)")
    if len(problems.items) > n0:
        return None
    return Recording(
        id=rid, split=split, audio_path=audio_path,
        audio_sha256=audio["sha256"].lower() if audio.get("sha256") else None,
        pose_path=pose_path, pose_format=pose_format,
        pose_sha256=pose["sha256"].lower() if pose and pose.get("sha256") else None,
        labels_path=labels_path,
        labels_sha256=labels["sha256"].lower() if labels and labels.get("sha256") else None,
        audio_info=info, pose_n_frames=n_frames, pose_fps=fps,
        manifest_path=mpath, notes=notes, pose_options=pose_options)
