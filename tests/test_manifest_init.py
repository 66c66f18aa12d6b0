"""``analysis manifest init`` (analysis.corpus.discover): generated dataset folders in each
layout (side by side, BEAT2, StyleTalk, OpenFace, BVH), refusals, --test/--force, the demo
speaker's folder (whose own manifest is the oracle) and the StyleTalk samples (their SHA256SUMS)."""

from __future__ import annotations

import hashlib
import shutil
import wave
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import yaml

from analysis.__main__ import main
from analysis.core.errors import ManifestError, ParameterError
from analysis.corpus.discover import detect_format, discover, init_manifest
from analysis.corpus.manifest import load_manifest

SECONDS = 2.0
FPS = 30


def sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def wav(path: Path, seconds: float = SECONDS, tone: float = 0.0) -> Path:
    """A 16 kHz int16 wav; ``tone`` makes its bytes (and sha256) differ from the others'."""
    path.parent.mkdir(parents=True, exist_ok=True)
    n = int(seconds * 16000)
    x = (1000 * np.sin(2 * np.pi * (100 + tone) * np.arange(n) / 16000)).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1), w.setsampwidth(2), w.setframerate(16000)
        w.writeframes(x.tobytes())
    return path


def n_frames(seconds: float = SECONDS) -> int:
    return int(round(seconds * FPS))


def pose_csv(path: Path, k: int = 0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    n = n_frames()
    a = np.column_stack([np.arange(n) / FPS, np.full((n, 3), float(k))])
    np.savetxt(path, a, delimiter=",", fmt="%.6f", header="time,pitch,yaw,roll", comments="")
    return path


def openface_csv(path: Path, k: int = 0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = ["frame", "face_id", "timestamp", "confidence", "success", "pose_Rx", "pose_Ry", "pose_Rz"]
    lines = [", ".join(cols)] + [f"{i + 1}, 0, {i / FPS:.3f}, 0.98, 1, {0.01 * k}, 0.02, 0.0"
                                 for i in range(n_frames())]
    path.write_text("\n".join(lines) + "\n")
    return path


def bvh(path: Path, k: int = 0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    n = n_frames()
    rows = "\n".join(f"0 0 0 0 0 0 {k} {i % 7} 0" for i in range(n))
    path.write_text(f"""HIERARCHY
ROOT Hips
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Head
  {{
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {{
      OFFSET 0 5 0
    }}
  }}
}}
MOTION
Frames: {n}
Frame Time: {1 / FPS:.7f}
{rows}
""")
    return path


def smplx(path: Path, k: int = 0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    poses = np.zeros((n_frames(), 165))
    poses[:, 15 * 3] = 0.01 * k
    np.savez(path, poses=poses, mocap_frame_rate=np.array(FPS), betas=np.zeros(10))
    return path


def mat(path: Path, k: int = 0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    c = np.zeros((n_frames(), 257))
    c[:, 224] = 0.01 * k
    scipy.io.savemat(path, {"coeff": c, "transform_params": np.ones((n_frames(), 5))})
    return path


def check_manifest(out: Path, expect: dict[str, tuple]) -> None:
    """The manifest loads, and each id has the expected (split, audio, pose, format) with the
    sha256 computed here."""
    corpus = load_manifest(out)
    assert {r.id: r.split for r in corpus} == {k: v[0] for k, v in expect.items()}
    doc = yaml.safe_load(out.read_text())
    for entry in doc["recordings"]:
        split, audio, pose, fmt = expect[entry["id"]]
        rec = corpus[entry["id"]]
        assert rec.audio_path == audio.resolve() and entry["audio"]["sha256"] == sha(audio)
        if pose is None:
            assert rec.pose_path is None and "pose" not in entry
        else:
            assert rec.pose_path == pose.resolve() and rec.pose_format == fmt
            assert entry["pose"]["sha256"] == sha(pose)
            rec.load_pose()


def test_side_by_side_csv_with_synth_and_other_files(tmp_path, capsys):
    d = tmp_path / "data"
    for i, s in enumerate(("a", "b", "c")):
        wav(d / f"{s}.wav", tone=i), pose_csv(d / f"{s}.csv", i)
    wav(d / "new.wav", tone=9)
    (d / "README.md").write_text("about\n")
    (d / ".hidden.csv").write_text("junk\n")
    out = tmp_path / "m.yaml"
    assert main(["manifest", "init", str(d), "--out", str(out)]) == 0
    check_manifest(out, {"a": ("train", d / "a.wav", d / "a.csv", "csv"),
                         "b": ("train", d / "b.wav", d / "b.csv", "csv"),
                         "c": ("test", d / "c.wav", d / "c.csv", "csv"),
                         "new": ("synth", d / "new.wav", None, None)})
    text = out.read_text()
    assert "license: unknown" in text and "# license: unknown" in text
    assert load_manifest(out).name == "data"
    printed = capsys.readouterr().out
    assert "test recording(s): c (the last paired one" in printed and ".md" in printed


def test_beat2_layout_two_speakers_same_stems(tmp_path):
    """BEAT2: <speaker>/smplxflame_30/*.npz + <speaker>/wave16k/*.wav; the same take name under
    two speakers gets the speaker as a prefix; the metadata csv at the top is no pose file."""
    d = tmp_path / "beat2"
    expect = {}
    for j, spk in enumerate(("2_scott", "4_lawrence")):
        for i, take in enumerate(("0_1_1", "0_2_2")):
            a = wav(d / spk / "wave16k" / f"{take}.wav", tone=10 * j + i)
            p = smplx(d / spk / "smplxflame_30" / f"{take}.npz", 10 * j + i)
            expect[f"{spk}_{take}"] = ("train", a, p, "smplx-npz")
    (d / "train_test_split.csv").write_text("id,type\n0_1_1,train\n")
    (d / "2_scott" / "textgrid").mkdir()
    (d / "2_scott" / "textgrid" / "0_1_1.TextGrid").write_text("x")
    out = d / "manifest.yaml"
    path, found = init_manifest(d, out, test="2_scott_0_2_2,4_lawrence_0_2_2", license="BEAT2 licence",
                                name="beat2-two")
    for rid in ("2_scott_0_2_2", "4_lawrence_0_2_2"):
        expect[rid] = ("test",) + expect[rid][1:]
    check_manifest(out, expect)
    assert found.test_chosen and found.layouts == {"sibling folders"}
    assert [p.name for p in found.not_pose] == ["train_test_split.csv"]
    doc = yaml.safe_load(out.read_text())
    assert doc["license"] == "BEAT2 licence" and doc["name"] == "beat2-two"
    assert doc["recordings"][0]["audio"]["path"] == "2_scott/wave16k/0_1_1.wav"  # relative


def test_styletalk_openface_and_bvh_layouts(tmp_path):
    st = tmp_path / "st"
    for i, c in enumerate(("clip1", "clip2")):
        wav(st / "wav" / f"{c}.wav", tone=i), mat(st / "3DMM" / f"{c}.mat", i)
    (st / "video").mkdir()
    (st / "video" / "clip1.mp4").write_bytes(b"\0")
    check_manifest(init_manifest(st, tmp_path / "st.yaml")[0],
                   {"clip1": ("train", st / "wav/clip1.wav", st / "3DMM/clip1.mat", "deep3dface-mat"),
                    "clip2": ("test", st / "wav/clip2.wav", st / "3DMM/clip2.mat", "deep3dface-mat")})
    of = tmp_path / "of"
    for i, c in enumerate(("s1", "s2", "s3")):
        wav(of / "audio" / f"{c}.wav", tone=i), openface_csv(of / "openface" / f"{c}.csv", i)
    check_manifest(init_manifest(of, tmp_path / "of.yaml", format="openface")[0],
                   {c: ("test" if c == "s3" else "train", of / f"audio/{c}.wav",
                        of / f"openface/{c}.csv", "openface") for c in ("s1", "s2", "s3")})
    bv = tmp_path / "bv"
    for i, c in enumerate(("t1", "t2")):
        wav(bv / f"{c}.wav", tone=i), bvh(bv / f"{c}.bvh", i)
    check_manifest(init_manifest(bv, tmp_path / "bv.yaml", test="t1")[0],
                   {"t1": ("test", bv / "t1.wav", bv / "t1.bvh", "bvh"),
                    "t2": ("train", bv / "t2.wav", bv / "t2.bvh", "bvh")})


def test_csv_header_tells_csv_from_openface(tmp_path):
    d = tmp_path / "mix"
    wav(d / "x.wav"), pose_csv(d / "x.csv")
    wav(d / "y.wav", tone=1), openface_csv(d / "y.csv")
    assert detect_format(d / "x.csv") == "csv" and detect_format(d / "y.csv") == "openface"
    found = discover(d)
    assert {r.id: r.pose_format for r in found.paired} == {"x": "csv", "y": "openface"}
    with pytest.raises(ManifestError, match="is a openface file, not csv"):
        discover(d, format="csv")


def test_refusals_in_one_message(tmp_path):
    d = tmp_path / "bad"
    wav(d / "ok1.wav"), pose_csv(d / "ok1.csv")
    wav(d / "ok2.wav", tone=1), pose_csv(d / "ok2.csv", 1)
    pose_csv(d / "orphan.csv")                                     # pose without speech
    wav(d / "twice.wav", tone=2), pose_csv(d / "twice.csv"), bvh(d / "twice.bvh")  # two poses
    (d / "broken.wav").write_bytes(b"RIFF0000WAVEjunk")            # unreadable speech
    pose_csv(d / "broken.csv")
    (d / "bad.npz").write_bytes(b"not a zip")                      # unreadable pose suffix
    with pytest.raises(ManifestError) as err:
        init_manifest(d, tmp_path / "m.yaml")
    msg = str(err.value)
    assert "4 problems" in msg
    assert "orphan.csv has no speech" in msg and "two pose files for stem 'twice'" in msg
    assert "broken.wav" in msg and "bad.npz" in msg
    assert not (tmp_path / "m.yaml").exists()


def test_fewer_than_two_paired_and_missing_dir(tmp_path):
    d = tmp_path / "one"
    wav(d / "a.wav"), pose_csv(d / "a.csv"), wav(d / "b.wav", tone=1)
    with pytest.raises(ManifestError, match="1 paired recording"):
        discover(d)
    with pytest.raises(ManifestError, match="does not exist"):
        discover(tmp_path / "nowhere")


def test_never_overwrites_and_test_ids_checked(tmp_path):
    d = tmp_path / "d"
    for i, s in enumerate(("a", "b")):
        wav(d / f"{s}.wav", tone=i), pose_csv(d / f"{s}.csv", i)
    out = tmp_path / "m.yaml"
    out.write_text("keep me\n")
    assert main(["manifest", "init", str(d), "--out", str(out)]) == 2
    assert out.read_text() == "keep me\n"
    with pytest.raises(ParameterError, match="zz is not a paired recording"):
        init_manifest(d, out, test="zz", force=True)
    with pytest.raises(ParameterError, match="leave at least one"):
        init_manifest(d, out, test="a,b", force=True)
    assert out.read_text() == "keep me\n"
    assert main(["manifest", "init", str(d), "--out", str(out), "--force", "--test", "a"]) == 0
    assert {r.id: r.split for r in load_manifest(out)} == {"a": "test", "b": "train"}


def test_manifest_that_would_not_load_is_not_written(tmp_path):
    """Speech of 2 s beside a pose of 5 s: load_manifest's duration check, nothing written."""
    d = tmp_path / "d"
    wav(d / "a.wav"), pose_csv(d / "a.csv")
    wav(d / "b.wav", seconds=5.0, tone=1), pose_csv(d / "b.csv", 1)
    with pytest.raises(ManifestError, match="(?s)does not validate.*differ by more than"):
        init_manifest(d, tmp_path / "m.yaml")
    assert not list(tmp_path.glob("*m.yaml*"))


def test_demo_folder_gives_the_demo_manifest(tmp_path, monkeypatch):
    """The demo speaker's folder (audio/, pose/, labels/ siblings): init finds the recordings,
    splits and checksums of the manifest build_demo_corpus wrote (labels aside)."""
    from analysis.demo import build_demo_corpus

    monkeypatch.setenv("ANALYSIS_DATA_DIR", str(tmp_path / "data"))
    demo = build_demo_corpus(seed=3, duration_s=4.0)
    ref = yaml.safe_load(demo.read_text())["recordings"]
    out, found = init_manifest(demo.parent, tmp_path / "init.yaml")
    got = {r.id: r for r in load_manifest(out)}
    want = load_manifest(demo)
    assert set(got) == set(want.ids)
    for e in ref:
        r = got[e["id"]]
        assert r.split == e["split"] and r.audio_path == want[e["id"]].audio_path
        assert r.pose_path == want[e["id"]].pose_path
    assert sorted(p.name for p in found.not_pose) == sorted(f"{e['id']}.npz" for e in ref)


def test_styletalk_samples(shared_data, tmp_path):
    """The real samples: 4 pairs of 3DMM/*.mat + wav/*.wav; every sha256 as SHA256SUMS says."""
    root = shared_data / "styletalk-samples"
    if not root.is_dir():
        pytest.skip("styletalk-samples absent from ../shared/data")
    out, found = init_manifest(root, tmp_path / "st.yaml", license="MIT (repository)")
    sums = {}
    for line in (root / "SHA256SUMS").read_text().splitlines():
        if line.strip():
            digest, name = line.split(maxsplit=1)
            sums[name.lstrip("*").lstrip("./")] = digest
    corpus = load_manifest(out)
    assert len(corpus) == 4 and [r.id for r in corpus.test] == [found.paired[-1].id]
    checked = 0
    for r in found.recordings:
        for p, digest in ((r.audio, r.audio_sha256), (r.pose, r.pose_sha256)):
            key = p.relative_to(root).as_posix()
            if key in sums:
                assert digest == sums[key]
                checked += 1
    assert checked == 8
    assert all(r.pose_format == "deep3dface-mat" for r in corpus)


@pytest.mark.slow
def test_init_manifest_runs_with_analysis_run(tmp_path, monkeypatch):
    """A copy of the smoke demo's wav/csv files (no labels), init, then `analysis run --smoke`."""
    from analysis.demo import build_demo_corpus

    monkeypatch.setenv("ANALYSIS_DATA_DIR", str(tmp_path / "data"))
    monkeypatch.setenv("ANALYSIS_RUNS_DIR", str(tmp_path / "runs"))
    demo = build_demo_corpus(seed=0, duration_s=10.0).parent
    d = tmp_path / "copy"
    shutil.copytree(demo / "audio", d / "wav"), shutil.copytree(demo / "pose", d / "head")
    out, _ = init_manifest(d, tmp_path / "m.yaml", license="CC0")
    assert main(["run", "--manifest", str(out), "--out", str(tmp_path / "runs" / "r"), "--smoke",
                 "--no-progress", "--set", "n_draws=2", "--set", "n_init=1"]) == 0
    assert (tmp_path / "runs" / "r" / "metrics.json").is_file()
