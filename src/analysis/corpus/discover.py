"""A manifest from a dataset folder: ``analysis manifest init DIR --out FILE``.

:func:`discover` walks a folder recursively, pairs speech and head-pose files by file stem,
detects each pose file's format and computes every sha256; :func:`init_manifest` writes the
result as a corpus manifest (:mod:`analysis.corpus.manifest`) that :func:`load_manifest` loads
and ``analysis run`` runs unchanged.

Layouts found (any mix, at any depth)
    * side by side: ``take1.wav`` beside ``take1.csv`` (or ``.bvh``, ``.npz``, ``.mat``);
    * sibling folders, one per kind, as the datasets ship them: BEAT2
      ``<speaker>/smplxflame_30/<take>.npz`` + ``<speaker>/wave16k/<take>.wav``, StyleTalk /
      Deep3DFaceRecon ``3DMM/<clip>.mat`` + ``wav/<clip>.wav``, ``openface/*.csv`` +
      ``audio/*.wav``, ``bvh/*.bvh`` + ``wav/*.wav``.

Pairing rule (choice): a file's *anchor* is its own folder when that folder holds both speech
and pose files, else the folder above it (the sibling-folder layouts); two files pair when they
have the same anchor and the same stem. Speech is ``.wav``; pose candidates are ``.csv``,
``.bvh``, ``.npz`` and ``.mat``; everything else (videos, READMEs, checksums) is ignored and
counted. Hidden files and folders (``.name``) are skipped.

Format detection (``format="auto"``)
    ``.csv``: the header tells them apart — exactly ``time,pitch,yaw,roll`` is ``csv``, a header
    with ``timestamp, pose_Rx, pose_Ry, pose_Rz`` is ``openface``; ``.bvh`` is ``bvh``; ``.npz``
    holding a ``poses`` array is ``smplx-npz``; ``.mat`` holding ``coeff`` or ``angle`` is
    ``deep3dface-mat``. A readable file of a candidate suffix that is none of these (BEAT2's
    ``train_test_split.csv``, an ``.npz`` of other arrays) is not a pose file: it is ignored and
    named in the summary. With an explicit ``format`` only that format's suffix counts as pose,
    and every such file must be of that format (else a problem).

Splits (choice): paired recordings in the order of their relative paths; the test recording is
the last paired one unless ``test`` names others (the caller prints which); the rest are
``train``; speech without pose is ``split: synth``. Ids are the stems (characters outside
``[A-Za-z0-9._-]`` become ``_``); a stem found under two anchors gets its anchor's relative path
as a prefix (``speakerA_take1``). Paths in the manifest are relative to the manifest's folder
when the files lie under it, else absolute.

Refusals: one :class:`~analysis.core.errors.ManifestError` lists every pose file without
speech, every unreadable file (speech whose wav header is broken, a pose file its reader
rejects), every stem with two pose files, and fewer than two paired recordings; then the
written manifest is loaded with :func:`load_manifest` before it replaces anything (durations,
train/test overlap), so a manifest that would not load is never written. ``out`` is never
overwritten without ``force``.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import os
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis.core.errors import AnalysisError, ManifestError, ParameterError
from analysis.corpus import formats as pformats
from analysis.corpus import io as cio
from analysis.corpus.manifest import load_manifest, sha256_file

__all__ = ["DiscoveredRecording", "Discovery", "discover", "init_manifest", "detect_format",
           "INIT_FORMATS"]

#: Values of ``--format``: ``auto`` or one pose format read from a single file.
INIT_FORMATS = ("auto", "csv", "openface", "bvh", "smplx-npz", "deep3dface-mat")
AUDIO_SUFFIXES = (".wav",)
#: Pose-candidate suffix → the formats it may hold.
POSE_SUFFIXES = {".csv": ("csv", "openface"), ".bvh": ("bvh",), ".npz": ("smplx-npz",),
                 ".mat": ("deep3dface-mat",)}
_OPENFACE_COLUMNS = ("timestamp", "pose_Rx", "pose_Ry", "pose_Rz")
_BAD_ID_CHARS = re.compile(r"[^A-Za-z0-9._-]+")


class _NotPose(Exception):
    """A readable file of a pose suffix that holds no head pose (ignored in auto mode)."""


def detect_format(path: str | os.PathLike) -> str:
    """The pose format of one file from its suffix and content (see the module docstring).

    Raises
    ------
    ManifestError
        The file cannot be read, or is of a pose suffix but holds no pose of a known format.
    """
    path = Path(path)
    try:
        return _detect(path)
    except _NotPose as exc:
        raise ManifestError(f"{path} is not a pose file: {exc}") from None


def _detect(path: Path) -> str:
    """Format name; :class:`_NotPose` for a readable non-pose file; ManifestError if unreadable."""
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        return "bvh"
    if suffix == ".csv":
        try:
            with open(path, encoding="utf-8-sig", newline="") as f:
                first = f.readline()
        except (OSError, UnicodeDecodeError) as exc:
            raise ManifestError(f"cannot read {path}: {exc}") from None
        header = [h.strip() for h in next(csv.reader(io.StringIO(first)), [])]
        if tuple(header) == cio.POSE_HEADER:
            return "csv"
        if all(c in header for c in _OPENFACE_COLUMNS):
            return "openface"
        raise _NotPose(f"its header {','.join(header[:6])!r} is neither time,pitch,yaw,roll "
                       "(csv) nor OpenFace's (timestamp, pose_Rx, pose_Ry, pose_Rz)")
    if suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                names = list(z.files)
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise ManifestError(f"cannot read {path} as an npz: {exc}") from None
        if "poses" in names:
            return "smplx-npz"
        raise _NotPose(f"it has no 'poses' array (it has {', '.join(names) or 'nothing'})")
    if suffix == ".mat":
        import scipy.io  # late, as the deep3dface-mat reader: only .mat files need it
        try:
            names = [v[0] for v in scipy.io.whosmat(str(path))]
        except NotImplementedError:
            raise ManifestError(f"cannot read {path}: a MATLAB v7.3 (HDF5) file; re-save it with "
                                "scipy.io.savemat or MATLAB's save -v7") from None
        except (OSError, ValueError, TypeError) as exc:
            raise ManifestError(f"cannot read {path} as a .mat file: {exc}") from None
        if "coeff" in names or "angle" in names:
            return "deep3dface-mat"
        raise _NotPose(f"it has neither 'coeff' nor 'angle' (it has {', '.join(names) or 'nothing'})")
    raise _NotPose(f"suffix {suffix!r} is not a pose suffix ({', '.join(POSE_SUFFIXES)})")


@dataclass
class DiscoveredRecording:
    """One recording found: its id, speech, pose (None: synth) and their checksums."""

    id: str
    audio: Path
    audio_sha256: str
    pose: Path | None = None
    pose_format: str | None = None
    pose_sha256: str | None = None
    split: str = "train"


@dataclass
class Discovery:
    """What :func:`discover` found in ``root``.

    Attributes
    ----------
    root : Path
    recordings : list of DiscoveredRecording
        Paired ones (train, then the test ones in their place) and synth, in path order.
    test_ids : list of str
    test_chosen : bool
        True when the caller named the test recordings, False for the default (last paired).
    ignored : list of Path
        Files that are neither speech nor pose (counted, never read beyond their suffix).
    not_pose : dict of Path → str
        Readable files of a pose suffix that hold no pose, with the reason.
    layouts : set of str
        ``side-by-side`` and/or ``sibling folders`` (for the summary).
    """

    root: Path
    recordings: list[DiscoveredRecording]
    test_ids: list[str]
    test_chosen: bool
    ignored: list[Path] = field(default_factory=list)
    not_pose: dict[Path, str] = field(default_factory=dict)
    layouts: set[str] = field(default_factory=set)

    @property
    def paired(self) -> list[DiscoveredRecording]:
        return [r for r in self.recordings if r.pose is not None]

    def split(self, name: str) -> list[DiscoveredRecording]:
        return [r for r in self.recordings if r.split == name]


def _walk(root: Path) -> list[Path]:
    files = []
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        files += [Path(dirpath) / f for f in sorted(filenames) if not f.startswith(".")]
    return files


def _clean_id(text: str) -> str:
    s = _BAD_ID_CHARS.sub("_", text).strip("_") or "rec"
    return s if s[0].isalnum() else f"r{s}"


def _parse_format(fmt: str) -> str:
    if fmt not in INIT_FORMATS:
        raise ParameterError(f"--format {fmt!r}: use one of {', '.join(INIT_FORMATS)}")
    return fmt


def discover(root: str | os.PathLike, *, format: str = "auto",
             test: str | list[str] | None = None) -> Discovery:
    """Find, pair, check and checksum the recordings under ``root`` (see the module docstring).

    Parameters
    ----------
    root : str or Path
        The dataset folder, walked recursively.
    format : str
        ``auto`` (detect each file) or one of the pose formats (only its suffix counts as pose).
    test : str or list of str, optional
        Ids of the test recordings (comma-separated in a string); default the last paired one.

    Raises
    ------
    ManifestError
        ``root`` is not a folder, or (one message listing all) pose files without speech,
        unreadable files, stems with two pose files, fewer than two paired recordings.
    ParameterError
        An unknown ``format``, or ``test`` naming ids that are not paired recordings.
    """
    fmt = _parse_format(format)
    root = Path(root).expanduser().resolve()
    if not root.is_dir():
        what = "does not exist" if not root.exists() else "is a file, not a folder"
        raise ManifestError(f"dataset folder {root} {what}; pass the folder that holds the "
                            "speech (.wav) and head-pose files")
    if fmt == "auto":
        pose_suffixes = set(POSE_SUFFIXES)
    else:
        pose_suffixes = {s for s, names in POSE_SUFFIXES.items() if fmt in names}
    files = _walk(root)
    audio = [p for p in files if p.suffix.lower() in AUDIO_SUFFIXES]
    cands = [p for p in files if p.suffix.lower() in pose_suffixes]
    ignored = [p for p in files if p not in set(audio) | set(cands)]
    problems: list[str] = []
    not_pose: dict[Path, str] = {}
    poses: dict[Path, str] = {}
    for p in cands:
        try:
            got = _detect(p)
        except _NotPose as exc:
            if fmt == "auto":
                not_pose[p] = str(exc)
            else:
                problems.append(f"{p} is not a {fmt} file: {exc}; remove it, or use --format auto")
            continue
        except ManifestError as exc:
            problems.append(f"unreadable file: {exc}")
            continue
        if fmt != "auto" and got != fmt:
            problems.append(f"{p} is a {got} file, not {fmt}; use --format auto or --format {got}")
            continue
        poses[p] = got

    kinds: dict[Path, set[str]] = {}
    for p in audio:
        kinds.setdefault(p.parent, set()).add("audio")
    for p in poses:
        kinds.setdefault(p.parent, set()).add("pose")
    layouts: set[str] = set()

    def anchor(p: Path) -> Path:
        if kinds[p.parent] == {"audio", "pose"} or p.parent == root:
            layouts.add("side-by-side")
            return p.parent
        layouts.add("sibling folders")
        return p.parent.parent

    groups: dict[tuple[Path, str], dict[str, list[Path]]] = {}
    for p in audio:
        groups.setdefault((anchor(p), p.stem), {"audio": [], "pose": []})["audio"].append(p)
    for p in poses:
        groups.setdefault((anchor(p), p.stem), {"audio": [], "pose": []})["pose"].append(p)

    rel = lambda p: p.relative_to(root).as_posix()  # noqa: E731 - messages only
    found: list[tuple[tuple[Path, str], Path, Path | None]] = []
    for key in sorted(groups, key=lambda k: (k[0].relative_to(root).as_posix(), k[1])):
        g = groups[key]
        if len(g["pose"]) > 1:
            problems.append(f"two pose files for stem {key[1]!r}: "
                            f"{', '.join(rel(p) for p in g['pose'])}; keep one (move the other "
                            "out of the folder)")
            continue
        if len(g["audio"]) > 1:  # .wav and .WAV, say
            problems.append(f"two speech files for stem {key[1]!r}: "
                            f"{', '.join(rel(p) for p in g['audio'])}; keep one")
            continue
        if not g["audio"]:
            problems.append(f"pose file {rel(g['pose'][0])} has no speech: no {key[1]}.wav beside "
                            "it or in a sibling folder; add the speech or move the pose file out")
            continue
        found.append((key, g["audio"][0], g["pose"][0] if g["pose"] else None))

    # check every file a reader will need (headers and pose files in full)
    for key, a, p in found:
        try:
            info = cio.wav_info(a)
            if info.n_frames == 0:
                problems.append(f"unreadable file: speech {a} is empty (0 samples)")
        except AnalysisError as exc:
            problems.append(f"unreadable file: {exc}")
        if p is not None:
            try:
                pformats.probe_pose(p, poses[p])
            except AnalysisError as exc:
                problems.append(f"unreadable file: {exc}")
    n_paired = sum(p is not None for _, _, p in found)
    if n_paired < 2:
        problems.append(f"{n_paired} paired recording(s) (speech + pose with the same stem) found "
                        f"in {root}; a corpus needs at least two (one train, one test)"
                        + (f"; {len(not_pose)} file(s) of a pose suffix hold no pose"
                           if not_pose else ""))
    if problems:
        if len(problems) == 1:
            raise ManifestError(f"manifest init {root}: {problems[0]}")
        body = "\n".join(f"  - {m}" for m in problems)
        raise ManifestError(f"manifest init {root}: {len(problems)} problems:\n{body}")

    # ids: the stem, prefixed by the anchor's path where a stem repeats
    stems: dict[str, int] = {}
    for (anc, stem), _, _ in found:
        stems[_clean_id(stem)] = stems.get(_clean_id(stem), 0) + 1
    recs = []
    for (anc, stem), a, p in found:
        rid = _clean_id(stem)
        if stems[rid] > 1:
            prefix = anc.relative_to(root).as_posix()
            rid = _clean_id(f"{prefix}_{stem}" if prefix != "." else stem)
        recs.append(DiscoveredRecording(rid, a, sha256_file(a), p, poses.get(p),
                                        sha256_file(p) if p is not None else None,
                                        "train" if p is not None else "synth"))
    ids = [r.id for r in recs]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise ManifestError(f"manifest init {root}: recordings {dup} get the same id once made "
                            "file-name safe; rename one of the files")
    paired = [r for r in recs if r.pose is not None]
    if test is None or test == "" or test == []:
        test_ids, chosen = [paired[-1].id], False
    else:
        test_ids = [t.strip() for t in test.split(",")] if isinstance(test, str) else list(test)
        unknown = [t for t in test_ids if t not in {r.id for r in paired}]
        if unknown:
            raise ParameterError(f"--test {','.join(test_ids)}: {', '.join(unknown)} is not a "
                                 f"paired recording; the paired ids are "
                                 f"{', '.join(r.id for r in paired)}")
        if len(set(test_ids)) >= len(paired):
            raise ParameterError(f"--test {','.join(test_ids)} names every paired recording; "
                                 "leave at least one for training")
        chosen = True
    for r in paired:
        if r.id in test_ids:
            r.split = "test"
    return Discovery(root, recs, test_ids, chosen, ignored, not_pose, layouts)


def _relpath(p: Path, base: Path) -> str:
    """``p`` relative to ``base`` when it lies under it (data and manifest move together), else
    absolute (a manifest kept apart from the data still finds it)."""
    try:
        return p.relative_to(base).as_posix()
    except ValueError:
        return p.as_posix()


def _yaml_str(s: str) -> str:
    import json
    return json.dumps(s, ensure_ascii=False)  # a JSON string is a YAML scalar


def manifest_text(found: Discovery, out: Path, *, name: str | None = None,
                  license: str | None = None) -> str:
    """The manifest ``init_manifest`` writes for ``found`` at ``out`` (paths relative to it)."""
    base = out.parent
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    counts = {s: len(found.split(s)) for s in ("train", "test", "synth")}
    lines = [f"# written by `analysis manifest init {found.root}` on {stamp}",
             f"# {counts['train']} train, {counts['test']} test, {counts['synth']} synth "
             f"recording(s); layout: {', '.join(sorted(found.layouts))}",
             f"name: {_yaml_str(name or found.root.name)}",
             f"description: {_yaml_str(f'recordings found in {found.root} by manifest init')}"]
    if license:
        lines.append(f"license: {_yaml_str(license)}")
    else:
        lines += ["# license: unknown — no --license was given; write the dataset's licence",
                  "# here before sharing results (every run's report shows it)",
                  "license: unknown"]
    lines.append("recordings:")
    for r in found.recordings:
        lines += [f"  - id: {_yaml_str(r.id)}", f"    split: {r.split}",
                  f"    audio: {{path: {_yaml_str(_relpath(r.audio, base))}, "
                  f"sha256: {r.audio_sha256}}}"]
        if r.pose is not None:
            lines.append(f"    pose: {{path: {_yaml_str(_relpath(r.pose, base))}, "
                         f"format: {r.pose_format}, sha256: {r.pose_sha256}}}")
    return "\n".join(lines) + "\n"


def init_manifest(root: str | os.PathLike, out: str | os.PathLike, *, format: str = "auto",
                  test: str | list[str] | None = None, license: str | None = None,
                  name: str | None = None, force: bool = False) -> tuple[Path, Discovery]:
    """:func:`discover` ``root``, write the manifest to ``out``, and check it loads.

    Returns
    -------
    (Path, Discovery)
        The manifest written (absolute) and what was found (for the caller's summary).

    Raises
    ------
    ManifestError
        As :func:`discover`, ``out`` existing without ``force`` (or being a folder), or the
        manifest failing :func:`load_manifest` (e.g. speech and pose durations that differ by
        more than 1 s); nothing is written then.
    """
    out_path = Path(out).expanduser().resolve()
    if out_path.is_dir():
        raise ManifestError(f"--out {out_path} is a folder; give a file name such as "
                            f"{out_path / 'manifest.yaml'}")
    if out_path.exists() and not force:
        raise ManifestError(f"--out {out_path} exists; choose another path or pass --force to "
                            "replace it")
    if name is not None and not name.strip():
        raise ParameterError("--name is empty; give the corpus a name (e.g. the speaker)")
    found = discover(root, format=format, test=test)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(f".{out_path.name}.init-tmp")
    tmp.write_text(manifest_text(found, out_path, name=name, license=license), encoding="utf-8")
    try:
        load_manifest(tmp)
    except ManifestError as exc:
        tmp.unlink()
        raise ManifestError(f"manifest init {found.root}: the manifest found does not validate, "
                            f"nothing was written to {out_path}:\n{exc}") from None
    tmp.replace(out_path)
    return out_path, found
