"""Corpus manifests, wav / pose-csv io, and validation of every bad input (issue 2)."""

from __future__ import annotations

import hashlib
import os
import re
import wave
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.io import wavfile

from analysis.corpus import io as cio
from analysis.corpus.io import read_pose_csv, read_wav, wav_info, write_pose_csv
from analysis.corpus.manifest import Corpus, Recording, load_manifest, sha256_file
from analysis.core.errors import AnalysisError, AudioError, ManifestError, PoseError

SR = 16000
FPS = 30


# --------------------------------------------------------------------------- helpers

def write_wav_int16(path: Path, samples: np.ndarray, sr: int = SR) -> Path:
    """samples: (n,) or (n, channels) int16, written with the stdlib wave module."""
    samples = np.asarray(samples, dtype="<i2")
    ch = 1 if samples.ndim == 1 else samples.shape[1]
    path.parent.mkdir(parents=True, exist_ok=True)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(ch)
        w.setsampwidth(2)
        w.setframerate(sr)
        w.writeframes(samples.tobytes())
    return path


def tone(n: int, seed: int) -> np.ndarray:
    """Deterministic int16 test signal."""
    r = np.random.default_rng(seed)
    return r.integers(-20000, 20000, size=n).astype(np.int16)


def pose_angles(n: int, seed: int) -> np.ndarray:
    r = np.random.default_rng(seed)
    return np.round(r.normal(0, 5, size=(n, 3)), 4)


def write_manifest(folder: Path, recordings: list[dict], **top) -> Path:
    doc = {"name": "tiny", "description": "test speaker", "license": "CC0"}
    doc.update(top)
    doc["recordings"] = recordings
    path = folder / "corpus.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.fixture
def corpus_dir(tmp_path) -> tuple[Path, list[dict]]:
    """A valid corpus: 2 train, 1 test, 1 synth; 3 s of audio and 90 pose frames each."""
    recs = []
    for i, (rid, split) in enumerate([("story1", "train"), ("story2", "train"),
                                      ("story3", "test"), ("new1", "synth")]):
        write_wav_int16(tmp_path / "audio" / f"{rid}.wav", tone(3 * SR, i))
        rec = {"id": rid, "split": split, "audio": f"audio/{rid}.wav"}
        if split != "synth":
            write_pose_csv(tmp_path / "pose" / f"{rid}.csv", pose_angles(3 * FPS, i), FPS)
            rec["pose"] = {"path": f"pose/{rid}.csv", "format": "csv"}
        recs.append(rec)
    (tmp_path / "labels").mkdir()
    np.savez(tmp_path / "labels" / "story1.npz", joint=np.arange(90) % 6, start=np.array([0, 45]))
    recs[0]["labels"] = "labels/story1.npz"
    return tmp_path, recs


def expect_error(folder: Path, recs: list[dict], *patterns: str, **top) -> str:
    path = write_manifest(folder, recs, **top)
    with pytest.raises(ManifestError) as info:
        load_manifest(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    for p in patterns:
        assert re.search(p, msg), f"{p!r} not in {msg!r}"
    return msg


# --------------------------------------------------------------------------- valid corpus

def test_load_valid_corpus(corpus_dir):
    folder, recs = corpus_dir
    recs[0]["audio"] = {"path": "audio/story1.wav",
                        "sha256": sha256_file(folder / "audio/story1.wav").upper()}
    recs[2]["pose"]["sha256"] = sha256_file(folder / "pose/story3.csv")
    corpus = load_manifest(str(write_manifest(folder, recs)))
    assert isinstance(corpus, Corpus)
    assert (corpus.name, corpus.description, corpus.license) == ("tiny", "test speaker", "CC0")
    assert corpus.path == (folder / "corpus.yaml").resolve()
    assert corpus.root == folder.resolve()
    assert [r.id for r in corpus.recordings] == ["story1", "story2", "story3", "new1"]
    assert [r.id for r in corpus.train] == ["story1", "story2"]
    assert [r.id for r in corpus.test] == ["story3"]
    assert [r.id for r in corpus.synth] == ["new1"]
    r1 = corpus["story1"]
    assert isinstance(r1, Recording)
    assert r1.audio_path == (folder / "audio/story1.wav").resolve()
    assert r1.audio_sha256 == hashlib.sha256((folder / "audio/story1.wav").read_bytes()).hexdigest()
    assert r1.pose_path == (folder / "pose/story1.csv").resolve()
    assert r1.pose_format == "csv" and r1.pose_sha256 is None
    assert corpus["story3"].pose_sha256 == sha256_file(folder / "pose/story3.csv")
    assert r1.notes == []
    assert corpus["new1"].pose_path is None and corpus["new1"].pose_format is None

    audio, sr = r1.load_audio()
    assert sr == 16000 and audio.dtype == np.float64 and audio.shape == (3 * SR,)
    np.testing.assert_array_equal(audio, tone(3 * SR, 0) / 32768.0)
    angles, fps = r1.load_pose()
    assert fps == 30.0 and angles.shape == (90, 3)
    np.testing.assert_allclose(angles, pose_angles(90, 0), atol=5e-7)

    labels = r1.load_labels()
    assert sorted(labels) == ["joint", "start"]
    np.testing.assert_array_equal(labels["joint"], np.arange(90) % 6)
    assert corpus["story2"].load_labels() is None
    assert r1.duration == 3.0 and r1.pose_duration == 3.0


def test_unknown_id_names_the_ids(corpus_dir):
    folder, recs = corpus_dir
    corpus = load_manifest(write_manifest(folder, recs))
    with pytest.raises(ManifestError, match="story9.*story1, story2, story3, new1"):
        corpus["story9"]


def test_synth_pose_is_an_error_to_load(corpus_dir):
    folder, recs = corpus_dir
    corpus = load_manifest(write_manifest(folder, recs))
    with pytest.raises(ManifestError, match="'new1'.*has no pose"):
        corpus["new1"].load_pose()


def test_absolute_paths_and_bare_pose_path(corpus_dir):
    folder, recs = corpus_dir
    recs[1]["audio"] = str((folder / "audio/story2.wav").resolve())
    recs[1]["pose"] = "pose/story2.csv"  # format inferred from .csv
    corpus = load_manifest(write_manifest(folder, recs))
    assert corpus["story2"].pose_format == "csv"
    assert corpus["story2"].audio_path == (folder / "audio/story2.wav").resolve()


# --------------------------------------------------------------------------- bad inputs

def test_manifest_missing(tmp_path):
    with pytest.raises(ManifestError, match="nope.yaml does not exist"):
        load_manifest(tmp_path / "nope.yaml")


def test_manifest_is_a_folder(tmp_path):
    with pytest.raises(ManifestError, match="is a folder, not a file; pass the path of a corpus"):
        load_manifest(tmp_path)


def test_unreadable_file_with_checksum(corpus_dir, monkeypatch):
    from analysis.corpus import manifest

    def deny(path, chunk=0):
        raise PermissionError(13, "Permission denied", str(path))

    folder, recs = corpus_dir
    recs[1]["audio"] = {"path": "audio/story2.wav", "sha256": "0" * 64}
    monkeypatch.setattr(manifest, "sha256_file", deny)
    expect_error(folder, recs, "recording 'story2'.*cannot read audio file.*Permission denied.*"
                               "check its permissions")


def test_yaml_does_not_parse(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\nrecordings: [\n  - id: a\n")
    with pytest.raises(ManifestError, match=r"bad.yaml is not valid YAML at line \d+.*fix"):
        load_manifest(path)


@pytest.mark.parametrize("text", ["- a\n- b\n", "just a string\n", ""])
def test_yaml_not_a_mapping(tmp_path, text):
    path = tmp_path / "list.yaml"
    path.write_text(text)
    with pytest.raises(ManifestError, match="list.yaml must be a YAML mapping"):
        load_manifest(path)


def test_unknown_top_level_key(corpus_dir):
    folder, recs = corpus_dir
    expect_error(folder, recs, "unknown top-level key.*'licence'",
                 "allowed keys are name, description, license, recordings", licence="x")


def test_missing_license(corpus_dir):
    folder, recs = corpus_dir
    path = folder / "corpus.yaml"
    path.write_text(yaml.safe_dump({"name": "x", "recordings": recs}))
    with pytest.raises(ManifestError, match="missing top-level key 'license'.*license: unknown"):
        load_manifest(path)


def test_empty_recordings(corpus_dir):
    folder, _ = corpus_dir
    expect_error(folder, [], "'recordings' must be a non-empty list")


def test_unknown_recording_key(corpus_dir):
    folder, recs = corpus_dir
    recs[1]["spilt"] = "train"
    expect_error(folder, recs, "recording 'story2'.*unknown key.*'spilt'",
                 "allowed keys are id, split, audio, pose, labels")


def test_unknown_audio_key(corpus_dir):
    folder, recs = corpus_dir
    recs[0]["audio"] = {"path": "audio/story1.wav", "md5": "abc"}
    expect_error(folder, recs, "recording 'story1'.*'md5' in audio.*allowed keys are path, sha256")


def test_missing_audio_file(corpus_dir):
    folder, recs = corpus_dir
    recs[2]["audio"] = "audio/gone.wav"
    expect_error(folder, recs, "recording 'story3'", "gone.wav does not exist",
                 "relative paths resolve against the manifest's folder")


def test_missing_pose_file(corpus_dir):
    folder, recs = corpus_dir
    recs[1]["pose"]["path"] = "pose/gone.csv"
    expect_error(folder, recs, "recording 'story2'.*pose file .*gone.csv does not exist")


def test_missing_labels_file(corpus_dir):
    folder, recs = corpus_dir
    recs[0]["labels"] = {"path": "labels/gone.npz"}
    expect_error(folder, recs, "recording 'story1'.*labels file .*gone.npz does not exist")


def test_labels_not_npz(corpus_dir):
    folder, recs = corpus_dir
    (folder / "labels/story1.npz").write_text("not a zip")
    expect_error(folder, recs, "recording 'story1'.*not an .npz archive.*numpy.savez")


def test_audio_sha256_mismatch_gives_expected_and_actual(corpus_dir):
    folder, recs = corpus_dir
    actual = sha256_file(folder / "audio/story2.wav")
    wrong = "0" * 64
    recs[1]["audio"] = {"path": "audio/story2.wav", "sha256": wrong}
    expect_error(folder, recs, "recording 'story2'", f"sha256 {actual}",
                 f"expects {wrong}", "update the checksum")


def test_pose_sha256_mismatch(corpus_dir):
    folder, recs = corpus_dir
    recs[0]["pose"]["sha256"] = "f" * 64
    actual = sha256_file(folder / "pose/story1.csv")
    expect_error(folder, recs, "recording 'story1'.*pose file", actual, "f" * 64)


def test_malformed_sha256(corpus_dir):
    folder, recs = corpus_dir
    recs[0]["audio"] = {"path": "audio/story1.wav", "sha256": "abc123"}
    expect_error(folder, recs, "recording 'story1'.*64 hex digits.*sha256sum")


def test_unknown_split(corpus_dir):
    folder, recs = corpus_dir
    recs[1]["split"] = "training"
    expect_error(folder, recs, "recording 'story2'.*unknown split 'training'.*train, test, synth")


def test_unknown_pose_format(corpus_dir):
    folder, recs = corpus_dir
    recs[0]["pose"]["format"] = "c3d"
    expect_error(folder, recs, "recording 'story1'.*unknown pose format 'c3d'.*format: csv")


def test_duplicate_ids(corpus_dir):
    folder, recs = corpus_dir
    recs[1]["id"] = "story1"
    expect_error(folder, recs, r"recording 'story1'.*duplicate id \(recordings\[0\] and "
                               r"recordings\[1\]\).*rename one")


@pytest.mark.parametrize("bad_id", [None, 7, "has space", "../up", ""])
def test_bad_id(corpus_dir, bad_id):
    folder, recs = corpus_dir
    recs[1]["id"] = bad_id
    expect_error(folder, recs, r"recordings\[1\] has id .*quote numbers")


def test_no_train_recording(corpus_dir):
    folder, recs = corpus_dir
    recs[0]["split"] = recs[1]["split"] = "test"
    msg = expect_error(folder, recs, "no recording has split: train.*at least one train")
    assert "split: test" not in msg


def test_no_test_recording(corpus_dir):
    folder, recs = corpus_dir
    del recs[2]
    expect_error(folder, recs, "no recording has split: test")


def test_unreadable_wav(corpus_dir):
    folder, recs = corpus_dir
    (folder / "audio/story2.wav").write_bytes(b"this is not a RIFF file at all" * 10)
    expect_error(folder, recs, "recording 'story2'.*story2.wav is not a readable wav.*ffmpeg")


def test_empty_wav(corpus_dir):
    folder, recs = corpus_dir
    write_wav_int16(folder / "audio/story3.wav", np.zeros(0, np.int16))
    expect_error(folder, recs, "recording 'story3'.*story3.wav is empty.*replace it")


def test_pose_with_nan(corpus_dir):
    folder, recs = corpus_dir
    path = folder / "pose/story2.csv"
    lines = path.read_text().splitlines()
    lines[11] = "0.333333,nan,1.0,2.0"
    path.write_text("\n".join(lines) + "\n")
    expect_error(folder, recs, r"recording 'story2'.*frame 10 \(line 12\): pitch is NaN",
                 "interpolate")


def test_pose_non_monotonic_time(corpus_dir):
    folder, recs = corpus_dir
    path = folder / "pose/story1.csv"
    lines = path.read_text().splitlines()
    lines[6], lines[7] = lines[7], lines[6]
    path.write_text("\n".join(lines) + "\n")
    expect_error(folder, recs, r"recording 'story1'.*frame 6 \(line 8\).*does not increase",
                 "strictly increasing")


def test_pose_non_constant_rate(corpus_dir):
    folder, recs = corpus_dir
    path = folder / "pose/story1.csv"
    lines = path.read_text().splitlines()
    del lines[21]  # a dropped frame: one period of 2/30 s
    path.write_text("\n".join(lines) + "\n")
    expect_error(folder, recs, r"recording 'story1'.*frames 19-20.*frame rate must be constant")


def test_pose_wrong_header(corpus_dir):
    folder, recs = corpus_dir
    path = folder / "pose/story3.csv"
    path.write_text(path.read_text().replace("time,pitch,yaw,roll", "t,yaw,pitch,roll"))
    expect_error(folder, recs, "recording 'story3'.*header 't,yaw,pitch,roll'.*"
                               "expected exactly 'time,pitch,yaw,roll'")


def test_pose_bad_row(corpus_dir):
    folder, recs = corpus_dir
    path = folder / "pose/story3.csv"
    path.write_text(path.read_text() + "3.000000,1.0,2.0\n")
    expect_error(folder, recs, "recording 'story3'.*line 92.*not 4 comma-separated numbers")


def test_pose_audio_duration_mismatch(corpus_dir):
    folder, recs = corpus_dir
    write_pose_csv(folder / "pose/story2.csv", pose_angles(4 * FPS + 4, 1), FPS, overwrite=True)
    expect_error(folder, recs, r"recording 'story2'.*pose lasts 4.13 s \(124 frames at 30 fps\)"
                               r" but audio lasts 3.00 s.*more than 1 s")


def test_duration_mismatch_under_one_second_is_accepted(corpus_dir):
    folder, recs = corpus_dir
    write_pose_csv(folder / "pose/story2.csv", pose_angles(3 * FPS + 27, 1), FPS, overwrite=True)
    corpus = load_manifest(write_manifest(folder, recs))
    assert corpus["story2"].pose_n_frames == 117


def test_pose_missing_for_train_and_test(corpus_dir):
    folder, recs = corpus_dir
    del recs[0]["pose"]
    recs[2]["pose"] = None
    msg = expect_error(folder, recs, "2 problems",
                       "recording 'story1'.*split train needs a pose",
                       "recording 'story3'.*split test needs a pose.*only synth")
    assert "no recording has split" not in msg


def test_all_problems_reported_together(corpus_dir):
    folder, recs = corpus_dir
    recs[0]["audio"] = "audio/gone.wav"
    recs[1]["split"] = "dev"
    recs[2]["pose"]["format"] = "c3d"
    expect_error(folder, recs, "3 problems", "'story1'.*gone.wav", "'story2'.*split 'dev'",
                 "'story3'.*format 'c3d'")


def test_errors_are_analysis_errors():
    assert issubclass(ManifestError, AnalysisError)
    assert issubclass(AudioError, AnalysisError) and issubclass(PoseError, AnalysisError)


# --------------------------------------------------------------------------- audio formats

def _sine(t, f, a):
    return a * np.sin(2 * np.pi * f * t)


@pytest.mark.parametrize("sr", [44100, 48000, 8000])
def test_stereo_and_other_rates_are_accepted(corpus_dir, sr):
    folder, recs = corpus_dir
    t = np.arange(3 * sr) / sr
    left, right = _sine(t, 300, 0.5), _sine(t, 300, 0.1)
    pcm = np.round(np.stack([left, right], axis=1) * 32767).astype(np.int16)
    write_wav_int16(folder / "audio/story2.wav", pcm, sr=sr)
    corpus = load_manifest(write_manifest(folder, recs))
    rec = corpus["story2"]
    assert rec.audio_info.n_channels == 2 and rec.audio_info.sample_rate == sr
    assert any("mixed down 2 channels" in n for n in rec.notes)
    assert any(f"resampled {sr} Hz -> 16000 Hz" in n for n in rec.notes)
    n_notes = len(rec.notes)
    audio, out_sr = rec.load_audio()
    assert out_sr == 16000 and audio.shape == (3 * SR,)
    assert len(rec.notes) == n_notes  # same facts are not recorded twice
    t16 = np.arange(3 * SR) / SR
    mid = slice(SR // 2, -SR // 2)  # away from the resampling filter's edge effects
    np.testing.assert_allclose(audio[mid], _sine(t16, 300, 0.3)[mid], atol=2e-3)


def test_read_wav_formats(tmp_path):
    x = np.array([0.0, 0.5, -0.5, 1.0, -1.0, 0.25])
    wavfile.write(tmp_path / "f32.wav", SR, x.astype(np.float32))
    wavfile.write(tmp_path / "i32.wav", SR, (x * 2**31).clip(-2**31, 2**31 - 1).astype(np.int32))
    wavfile.write(tmp_path / "u8.wav", SR, np.clip(x * 128 + 128, 0, 255).astype(np.uint8))
    i24 = np.clip(np.round(x * 2**23), -2**23, 2**23 - 1).astype(np.int64)
    with wave.open(str(tmp_path / "i24.wav"), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(3)
        w.setframerate(SR)
        w.writeframes(b"".join(int(v).to_bytes(3, "little", signed=True) for v in i24))
    for name, atol in [("f32", 0), ("i32", 1e-9), ("u8", 1 / 128), ("i24", 2**-22)]:
        y, sr, notes = read_wav(tmp_path / f"{name}.wav")
        assert sr == SR and notes == [], name
        np.testing.assert_allclose(y, x, atol=atol, err_msg=name)
        assert wav_info(tmp_path / f"{name}.wav").n_frames == 6


def test_float_wav_over_full_scale_is_clipped_with_a_note(tmp_path):
    wavfile.write(tmp_path / "hot.wav", SR, np.array([0.0, 1.5, -2.0, 0.5], np.float32))
    y, _, notes = read_wav(tmp_path / "hot.wav")
    np.testing.assert_array_equal(y, [0.0, 1.0, -1.0, 0.5])
    assert notes == ["hot.wav: clipped 2 samples outside [-1, 1]"]


def test_wav_info_reads_header_only(tmp_path):
    path = write_wav_int16(tmp_path / "a.wav", tone(12345, 3), sr=22050)
    info = wav_info(path)
    assert info == cio.WavInfo(12345, 22050, 1, "int16")
    assert info.duration == pytest.approx(12345 / 22050)


def test_read_wav_errors(tmp_path):
    with pytest.raises(AudioError, match="gone.wav does not exist"):
        read_wav(tmp_path / "gone.wav")
    write_wav_int16(tmp_path / "e.wav", np.zeros(0, np.int16))
    with pytest.raises(AudioError, match="e.wav is empty"):
        read_wav(tmp_path / "e.wav")
    with pytest.raises(AudioError, match="target_sr"):
        read_wav(tmp_path / "e.wav", target_sr=0)


# --------------------------------------------------------------------------- pose csv io

@pytest.mark.parametrize("fps", [30, 25, 29.97, 60])
def test_pose_csv_round_trip(tmp_path, rng, fps):
    angles = rng.normal(0, 10, size=(301, 3))
    path = write_pose_csv(tmp_path / "sub" / "p.csv", angles, fps)
    got, got_fps, times = read_pose_csv(path)
    assert got_fps == fps
    np.testing.assert_allclose(got, angles, atol=5e-7)
    np.testing.assert_allclose(times, np.arange(301) / fps, atol=5e-7)
    assert path.read_text().splitlines()[0] == "time,pitch,yaw,roll"
    assert path.read_text().splitlines()[2].startswith(f"{1 / fps:.6f},")


def test_pose_csv_exact_hand_made(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("time , pitch,yaw,roll\r\n1.0,1,2,3\r\n1.5,-1,-2,-3\r\n2.0,0.5,0,0\r\n\r\n")
    angles, fps, times = read_pose_csv(path)
    assert fps == 2.0
    np.testing.assert_array_equal(times, [1.0, 1.5, 2.0])
    np.testing.assert_array_equal(angles, [[1, 2, 3], [-1, -2, -3], [0.5, 0, 0]])


def test_write_pose_csv_never_overwrites_silently(tmp_path):
    path = write_pose_csv(tmp_path / "p.csv", np.zeros((5, 3)), 30)
    before = path.read_bytes()
    with pytest.raises(PoseError, match="p.csv already exists; pass overwrite=True"):
        write_pose_csv(path, np.ones((5, 3)), 30)
    assert path.read_bytes() == before
    write_pose_csv(path, np.ones((5, 3)), 30, overwrite=True)
    np.testing.assert_array_equal(read_pose_csv(path)[0], np.ones((5, 3)))


@pytest.mark.parametrize("angles, fps, pattern", [
    (np.zeros((5, 2)), 30, r"shape \(n_frames >= 2, 3\)"),
    (np.zeros((1, 3)), 30, r"shape \(n_frames >= 2, 3\)"),
    (np.array([[0, 0, 0], [np.nan, 0, 0]]), 30, "NaN or inf"),
    (np.zeros((5, 3)), 0, "fps=0 must be a positive"),
    (np.zeros((5, 3)), float("nan"), "must be a positive"),
])
def test_write_pose_csv_bad_input(tmp_path, angles, fps, pattern):
    with pytest.raises(PoseError, match=pattern):
        write_pose_csv(tmp_path / "p.csv", angles, fps)
    assert not (tmp_path / "p.csv").exists()


@pytest.mark.parametrize("text, pattern", [
    ("", "is empty"),
    ("time,pitch,yaw,roll\n0,1,2,3\n", r"1 frame\(s\); at least 2"),
    ("time,pitch,yaw,roll\n0,1,2,3\n0.1,1,x,3\n", "line 3.*not 4 comma-separated numbers"),
    ("time,pitch,yaw,roll\n0,1,2,3\n0.1,1,inf,3\n", r"frame 1 \(line 3\): yaw is NaN or inf"),
    ("time,pitch,yaw\n0,1,2\n", "expected exactly 'time,pitch,yaw,roll'"),
])
def test_read_pose_csv_errors(tmp_path, text, pattern):
    path = tmp_path / "p.csv"
    path.write_text(text)
    with pytest.raises(PoseError, match=pattern):
        read_pose_csv(path)


# --------------------------------------------------------------------------- real data

def test_real_data_round_trip(shared_data, tmp_path):
    """styletalk samples: real wav + pose csv derived from the 3DMM fits, with checksums."""
    from scipy.io import loadmat

    base = shared_data / "styletalk-samples"
    sums = {}
    for line in (base / "SHA256SUMS").read_text().splitlines():
        digest, name = line.split()
        sums[name] = digest
    clips = sorted(p.stem for p in (base / "wav").glob("*.wav"))
    assert len(clips) == 4
    recs = []
    for i, clip in enumerate(clips):
        assert sha256_file(base / "3DMM" / f"{clip}.mat") == sums[f"3DMM/{clip}.mat"]
        coeff = loadmat(base / "3DMM" / f"{clip}.mat")["coeff"]
        angles = np.degrees(coeff[:, 224:227].astype(np.float64))
        write_pose_csv(tmp_path / "pose" / f"{clip}.csv", angles, 30)
        recs.append({
            "id": clip, "split": "test" if i == 0 else "train",
            "audio": {"path": os.path.relpath(base / "wav" / f"{clip}.wav", tmp_path),
                      "sha256": sums[f"wav/{clip}.wav"]},
            "pose": {"path": f"pose/{clip}.csv", "format": "csv",
                     "sha256": sha256_file(tmp_path / "pose" / f"{clip}.csv")},
        })
    corpus = load_manifest(write_manifest(tmp_path, recs, license="styletalk samples, MIT "
                                          "repository licence; research and testing only"))
    assert len(corpus.train) == 3 and len(corpus.test) == 1
    for rec in corpus:
        assert rec.notes == []  # mono 16 kHz already
        assert abs(rec.pose_duration - rec.duration) <= 1.0
        audio, sr = rec.load_audio()
        angles, fps = rec.load_pose()
        assert sr == 16000 and fps == 30.0
        assert audio.size == rec.audio_info.n_frames and np.abs(audio).max() <= 1.0
        assert 0.001 < audio.std() < 0.5  # real speech, not silence or noise at full scale
        assert angles.shape[1] == 3 and 0.3 < angles.std(axis=0).max() < 20  # degrees


# --------------------------------------------------------------------------- documentation

def test_readme_example_manifest_loads(tmp_path):
    """The example in data_manifests/README.md is a valid manifest once its files exist."""
    from analysis.core import config

    text = (config.manifests_dir() / "README.md").read_text()
    doc = yaml.safe_load(re.search(r"```yaml\n(.*?)```", text, re.S).group(1))
    for i, rec in enumerate(doc["recordings"]):
        audio = rec["audio"] if isinstance(rec["audio"], dict) else {"path": rec["audio"]}
        if os.path.isabs(audio["path"]):
            audio["path"] = str(tmp_path / "elsewhere" / Path(audio["path"]).name)
        apath = tmp_path / audio["path"]
        write_wav_int16(apath, tone(2 * SR, i))
        if "sha256" in audio:
            audio["sha256"] = sha256_file(apath)
        rec["audio"] = audio
        if "pose" in rec:
            pose = rec["pose"] if isinstance(rec["pose"], dict) else {"path": rec["pose"]}
            write_pose_csv(tmp_path / pose["path"], pose_angles(2 * FPS, i), FPS)
            if "sha256" in pose:
                pose["sha256"] = sha256_file(tmp_path / pose["path"])
    path = tmp_path / "my-speaker.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    corpus = load_manifest(path)
    assert [len(corpus.train), len(corpus.test), len(corpus.synth)] == [3, 1, 1]
    assert corpus["story3"].pose_format == "csv"


def _extensible_wav(path: Path, samples: np.ndarray, sr: int, bits: int) -> Path:
    """A WAVE_FORMAT_EXTENSIBLE (0xFFFE) PCM file, as many recorders write (stdlib 3.11
    `wave` cannot open it)."""
    import struct

    samples = np.asarray(samples, dtype=np.int64)
    width = bits // 8
    ch = 1 if samples.ndim == 1 else samples.shape[1]
    data = b"".join(int(v).to_bytes(width, "little", signed=True) for v in samples.ravel())
    guid = struct.pack("<IHH8s", 1, 0, 0x10, bytes.fromhex("800000aa00389b71"))
    fmt = struct.pack("<HHIIHHHHI", 0xFFFE, ch, sr, sr * ch * width, ch * width, bits, 22,
                      bits, (1 << ch) - 1) + guid
    body = b"WAVE" + b"fmt " + struct.pack("<I", len(fmt)) + fmt + b"data" + \
        struct.pack("<I", len(data)) + data
    path.write_bytes(b"RIFF" + struct.pack("<I", len(body)) + body)
    return path


@pytest.mark.parametrize("bits", [16, 24])
def test_extensible_wav(tmp_path, bits):
    full = 2 ** (bits - 1)
    x = np.array([[0, 0], [full // 2, -full // 2], [-full, full - 1], [full // 4, 0]])
    path = _extensible_wav(tmp_path / "ext.wav", x, 48000, bits)
    assert wav_info(path)[:3] == (4, 48000, 2)
    # decode without resampling, to check values exactly: the mix-down is the channel mean
    y, sr, notes = read_wav(path, target_sr=48000)
    np.testing.assert_allclose(y, x.mean(axis=1) / full, atol=1e-12)
    assert notes == ["ext.wav: mixed down 2 channels to mono (channel mean)"]


# --------------------------------------------------------------------------- issue 8, item 8

def _write_pose_times(path: Path, times: np.ndarray, angles: np.ndarray) -> None:
    rows = "".join(f"{t:.6f},{p:.6f},{y:.6f},{r:.6f}\n" for t, (p, y, r) in zip(times, angles))
    path.write_text("time,pitch,yaw,roll\n" + rows)


def test_pose_starting_after_zero_is_refused_with_its_offset(corpus_dir):
    """Frame k is put at k / fps on the audio clock: a pose starting at 2 s would shift every
    gesture by 2 s against the speech."""
    folder, recs = corpus_dir
    _write_pose_times(folder / "pose/story2.csv", 2.0 + np.arange(90) / FPS, pose_angles(90, 1))
    expect_error(folder, recs, r"recording 'story2'.*starts at time 2\.000000 s, not 0.*"
                               r"60\.0 frames.*cut the first 2\.000000 s from the audio")


def test_pose_starting_before_zero_is_refused(corpus_dir):
    folder, recs = corpus_dir
    _write_pose_times(folder / "pose/story3.csv", -0.5 + np.arange(90) / FPS, pose_angles(90, 2))
    expect_error(folder, recs, r"recording 'story3'.*starts at time -0\.500000 s.*drop the pose rows")


def test_pose_start_within_half_a_frame_is_accepted(corpus_dir):
    """Frame-centre stamps (k + ½) / fps still put frame k nearest to k / fps."""
    folder, recs = corpus_dir
    _write_pose_times(folder / "pose/story2.csv", (np.arange(90) + 0.5) / FPS, pose_angles(90, 1))
    corpus = load_manifest(write_manifest(folder, recs))
    angles, fps = corpus["story2"].load_pose()
    assert fps == FPS and angles.shape == (90, 3)


def test_load_pose_refuses_a_file_changed_after_validation(corpus_dir):
    folder, recs = corpus_dir
    corpus = load_manifest(write_manifest(folder, recs))
    _write_pose_times(folder / "pose/story1.csv", 1.0 + np.arange(90) / FPS, pose_angles(90, 0))
    with pytest.raises(ManifestError, match=r"'story1'.*starts at time 1\.000000 s"):
        corpus["story1"].load_pose()


def _truncate(path: Path, keep: float) -> None:
    b = path.read_bytes()
    path.write_bytes(b[:int(len(b) * keep)])


def test_truncated_wav_is_refused_not_warned(corpus_dir, tmp_path):
    """Header declares 3 s, the file holds 1.5 s: an error naming both, not a shorter recording."""
    folder, recs = corpus_dir
    wav = folder / "audio/story2.wav"
    _truncate(wav, 0.5)
    expect_error(folder, recs, r"recording 'story2'.*story2.wav is truncated: its header declares "
                               r"96000 bytes.*3\.00 s.*1\.50 s.*again")
    with pytest.raises(AudioError, match="truncated"):
        wav_info(wav)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning may escape: it is an error
        with pytest.raises(AudioError, match="story2.wav is truncated"):
            read_wav(wav)


def test_truncated_float_wav_is_refused(tmp_path):
    wav = tmp_path / "f.wav"
    wavfile.write(wav, SR, np.linspace(-0.5, 0.5, 2 * SR).astype(np.float32))
    _truncate(wav, 0.6)
    with pytest.raises(AudioError, match=r"f\.wav"):
        read_wav(wav)


def test_wav_with_trailing_chunk_is_complete(tmp_path):
    """A LIST chunk after the data (as many editors write) is not mistaken for truncation."""
    wav = write_wav_int16(tmp_path / "a.wav", tone(SR, 0))
    b = bytearray(wav.read_bytes())
    extra = b"LIST" + (5).to_bytes(4, "little") + b"INFOx" + b"\0"
    b += extra
    b[4:8] = (len(b) - 8).to_bytes(4, "little")
    wav.write_bytes(bytes(b))
    assert wav_info(wav).n_frames == SR
    assert read_wav(wav)[0].shape == (SR,)


def test_same_audio_file_in_train_and_test_is_refused(corpus_dir):
    folder, recs = corpus_dir
    recs[2]["audio"] = "audio/story1.wav"   # test story3 reuses train story1's audio
    expect_error(folder, recs, r"recording 'story3': test recording's audio .*story1.wav is the "
                               r"same file, the audio of train recording 'story1'")


def test_same_pose_content_under_another_name_is_refused(corpus_dir):
    folder, recs = corpus_dir
    (folder / "pose/copy.csv").write_bytes((folder / "pose/story2.csv").read_bytes())
    recs[2]["pose"] = {"path": "pose/copy.csv", "format": "csv"}
    expect_error(folder, recs, r"recording 'story3': test recording's pose .*copy.csv has the same "
                               r"sha256 as .*story2.csv, the pose of train recording 'story2'")


def test_duplicate_within_train_or_with_synth_is_allowed(corpus_dir):
    folder, recs = corpus_dir
    recs[1]["audio"] = "audio/story1.wav"   # train twice: only weights it twice
    recs[3]["audio"] = "audio/story3.wav"   # synth may be any speech
    corpus = load_manifest(write_manifest(folder, recs))
    assert len(corpus.train) == 2
