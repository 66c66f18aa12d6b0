"""Pose importers (issue 13): each format's file built from planted angles, read back < 1e-6°.

Oracle: scipy.spatial.transform.Rotation (an independent implementation of Euler angles,
axis-angle and matrix products); the readers use their own numpy code.
"""

from __future__ import annotations

import wave
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import yaml
from scipy.spatial.transform import Rotation

from analysis.corpus import formats as pf
from analysis.corpus.bvh import parse_bvh
from analysis.corpus.manifest import load_manifest
from analysis.core.errors import ManifestError, PoseError
from analysis.core.rotations import axis_rotation, euler_to_matrix, matrix_to_euler

C = np.diag([1.0, -1.0, -1.0])
TOL = 1e-6  # degrees


def planted(n: int, seed: int) -> np.ndarray:
    """Random [pitch, yaw, roll] degrees, away from gimbal lock."""
    r = np.random.default_rng(seed)
    return np.column_stack([r.uniform(-40, 40, n), r.uniform(-60, 60, n), r.uniform(-40, 40, n)])


def R_project(a: np.ndarray) -> np.ndarray:
    """Oracle R = Rz(roll)·Ry(yaw)·Rx(pitch): scipy's intrinsic 'ZYX' with [roll, yaw, pitch]."""
    return Rotation.from_euler("ZYX", a[:, ::-1], degrees=True).as_matrix()


def write_wav(path: Path, seconds: float, sr: int = 16000) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1), w.setsampwidth(2), w.setframerate(sr)
        w.writeframes(np.zeros(int(seconds * sr), "<i2").tobytes())
    return path


def manifest_with(folder: Path, pose: dict, seconds: float) -> Path:
    """r1 (train) has the pose under test; r2 (test) its own speech and a still csv pose, since
    a test recording may not reuse a train recording's files (manifest validation)."""
    write_wav(folder / "a.wav", seconds)
    write_wav(folder / "b.wav", seconds, sr=22050)  # other content: another sha256
    n = int(round(seconds * 30))
    np.savetxt(folder / "r2.csv", np.column_stack([np.arange(n) / 30, np.zeros((n, 3))]),
               delimiter=",", fmt="%.6f", header="time,pitch,yaw,roll", comments="")
    recs = [{"id": "r1", "split": "train", "audio": "a.wav", "pose": pose},
            {"id": "r2", "split": "test", "audio": "b.wav", "pose": "r2.csv"}]
    path = folder / "m.yaml"
    path.write_text(yaml.safe_dump({"name": "t", "license": "CC0", "recordings": recs}))
    return path


def _old_corpus_to_euler(R: np.ndarray) -> np.ndarray:
    """The corpus layer's former private copy of matrix_to_euler (before issue 19), verbatim."""
    yaw = np.arcsin(np.clip(-R[:, 2, 0], -1.0, 1.0))
    locked = np.hypot(R[:, 0, 0], R[:, 1, 0]) < 1e-9
    pitch = np.where(locked, np.arctan2(-R[:, 1, 2], R[:, 1, 1]),
                     np.arctan2(R[:, 2, 1], R[:, 2, 2]))
    roll = np.where(locked, 0.0, np.arctan2(R[:, 1, 0], R[:, 0, 0]))
    out = np.rad2deg(np.stack([pitch, yaw, roll], axis=1))
    out[:, [0, 2]] = np.where(out[:, [0, 2]] <= -180.0, out[:, [0, 2]] + 360.0, out[:, [0, 2]])
    return out


def _old_axis(axis: str, a: np.ndarray) -> np.ndarray:
    """The former private _rx/_ry/_rz, verbatim."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    rows = {"X": ([o, z, z], [z, c, -s], [z, s, c]), "Y": ([c, z, s], [z, o, z], [-s, z, c]),
            "Z": ([c, -s, z], [s, c, z], [z, z, o])}[axis]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def test_core_rotations_are_the_formats_former_copies():
    """The pose formats now use analysis.core.rotations; it gives bit-identical results to
    the copies they used to carry (so every format's angles are unchanged)."""
    a = planted(200, 1)
    a[:5, 1] = [90, -90, 89.9999999, 0, 0]  # gimbal lock and near it
    R = euler_to_matrix(a)
    np.testing.assert_array_equal(matrix_to_euler(R), _old_corpus_to_euler(R))
    rad = np.deg2rad(a[:, 0])
    for axis in "XYZ":
        np.testing.assert_array_equal(axis_rotation(axis, rad), _old_axis(axis, rad))
        np.testing.assert_array_equal(axis_rotation(axis, 0.3), _old_axis(axis, np.float64(0.3)))


# --------------------------------------------------------------------------- OpenFace

def write_openface(path: Path, rad: np.ndarray, *, success=None, confidence=None,
                   fps: float = 30.0, faces=None) -> Path:
    n = len(rad)
    success = np.ones(n, int) if success is None else success
    confidence = np.full(n, 0.98) if confidence is None else confidence
    faces = np.zeros(n, int) if faces is None else faces
    cols = ["frame", "face_id", "timestamp", "confidence", "success", "pose_Tx", "pose_Ty",
            "pose_Tz", "pose_Rx", "pose_Ry", "pose_Rz", "AU01_r"]
    lines = [", ".join(cols)]
    for k in range(n):
        vals = [f"{k + 1}", f"{faces[k]}", f"{k / fps:.3f}", f"{confidence[k]:.2f}",
                f"{success[k]}", "10.0", "-5.0", "600.0",
                *(f"{v:.17g}" for v in rad[k]), "0.3"]
        lines.append(", ".join(vals))
    path.write_text("\n".join(lines) + "\n")
    return path


def openface_radians(a: np.ndarray) -> np.ndarray:
    """OpenFace's pose_R* for project angles: R_of = C·R·C, XYZ (= Rx·Ry·Rz) decomposition."""
    R_of = C @ R_project(a) @ C
    return Rotation.from_matrix(R_of).as_euler("XYZ")


def test_openface_round_trip(tmp_path):
    a = planted(90, 2)
    p = write_openface(tmp_path / "of.csv", openface_radians(a))
    d = pf.read_pose(p, "openface")
    assert d.fps == 30.0 and d.valid.all()
    np.testing.assert_allclose(d.angles, a, atol=TOL)


def test_openface_axes_small_angles(tmp_path):
    """OpenFace +Rx (nose down) = +pitch; +Ry and +Rz flip sign (y, z axes point the other way)."""
    rad = np.array([[0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1], [0, 0, 0]])
    d = pf.read_pose(write_openface(tmp_path / "of.csv", rad), "openface")
    np.testing.assert_allclose(d.angles[:3], -np.diag([-5.729578, 5.729578, 5.729578]),
                               atol=1e-5)


def test_openface_failed_frames_interpolated(tmp_path):
    a = planted(30, 3)
    succ = np.ones(30, int)
    conf = np.full(30, 0.95)
    succ[10:13] = 0          # tracker lost the face
    conf[20] = 0.3           # low confidence
    d = pf.read_pose(write_openface(tmp_path / "of.csv", openface_radians(a), success=succ,
                                    confidence=conf), "openface")
    assert np.flatnonzero(~d.valid).tolist() == [10, 11, 12, 20]
    np.testing.assert_allclose(d.angles[d.valid], a[d.valid], atol=TOL)
    for k, w in ((11, 0.5), (20, 0.5)):  # midpoints of their gaps (9..13 and 19..21)
        lo, hi = (9, 13) if k == 11 else (19, 21)
        np.testing.assert_allclose(d.angles[k], a[lo] + (a[hi] - a[lo]) * (k - lo) / (hi - lo),
                                   atol=TOL)
    assert any("4 of 30" in n for n in d.notes)


def test_openface_mostly_failed_is_an_error(tmp_path):
    a = planted(20, 4)
    succ = np.zeros(20, int)
    succ[:5] = 1
    p = write_openface(tmp_path / "bad.csv", openface_radians(a), success=succ)
    with pytest.raises(PoseError, match=r"bad\.csv.*15 of 20 frames failed.*min_confidence"):
        pf.read_pose(p, "openface")


def test_openface_bad_files(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("time,pitch,yaw,roll\n0,0,0,0\n")
    with pytest.raises(PoseError, match=r"x\.csv lacks column.*pose_Rx.*-pose"):
        pf.read_pose(p, "openface")
    faces = np.array([0, 1] * 5)
    q = write_openface(tmp_path / "multi.csv", np.zeros((10, 3)), faces=faces)
    with pytest.raises(PoseError, match=r"multi\.csv holds 2 faces"):
        pf.read_pose(q, "openface")


# --------------------------------------------------------------------------- BVH

BVH_ORDERS = {"Hips": "ZXY", "Spine": "ZYX", "Neck": "XZY", "Head": "YXZ"}


def write_bvh(path: Path, channels: dict[str, np.ndarray], frame_time: float = 1 / 30) -> Path:
    """Hips(6 ch) → Spine → Neck → Head → End Site, rotation orders from BVH_ORDERS."""
    def ch(name):
        return " ".join(f"{c}rotation" for c in BVH_ORDERS[name])
    text = f"""HIERARCHY
ROOT Hips
{{
  OFFSET 0.0 0.0 0.0
  CHANNELS 6 Xposition Yposition Zposition {ch('Hips')}
  JOINT Spine
  {{
    OFFSET 0.0 10.0 0.0
    CHANNELS 3 {ch('Spine')}
    JOINT Neck
    {{
      OFFSET 0.0 30.0 0.0
      CHANNELS 3 {ch('Neck')}
      JOINT Head
      {{
        OFFSET 0.0 8.0 1.0
        CHANNELS 3 {ch('Head')}
        End Site
        {{
          OFFSET 0.0 12.0 0.0
        }}
      }}
    }}
  }}
  JOINT LeftUpLeg
  {{
    OFFSET 9.0 0.0 0.0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {{
      OFFSET 0.0 -40.0 0.0
    }}
  }}
}}
MOTION
Frames: {len(channels['Hips'])}
Frame Time: {frame_time:.7f}
"""
    n = len(channels["Hips"])
    pos = np.tile([1.0, 90.0, -3.0], (n, 1))
    rows = np.column_stack([pos, channels["Hips"], channels["Spine"], channels["Neck"],
                            channels["Head"], np.zeros((n, 3))])
    text += "\n".join(" ".join(f"{v:.17g}" for v in r) for r in rows) + "\n"
    path.write_text(text)
    return path


def euler_channels(R: np.ndarray, name: str) -> np.ndarray:
    """BVH channel values (degrees, in file order) of local rotations R: intrinsic order."""
    return Rotation.from_matrix(R).as_euler(BVH_ORDERS[name], degrees=True)


@pytest.fixture
def bvh_case(tmp_path):
    """Planted head-relative-to-spine angles; random hips, spine, neck rotations."""
    n = 40
    a = planted(n, 5)
    r = np.random.default_rng(6)
    rand = {k: Rotation.random(n, random_state=int(r.integers(1 << 30))).as_matrix()
            for k in ("Hips", "Spine", "Neck")}
    head = np.transpose(rand["Neck"], (0, 2, 1)) @ R_project(a)   # R_neck · R_head = R(a)
    chans = {k: euler_channels(rand[k], k) for k in ("Hips", "Spine", "Neck")}
    chans["Head"] = euler_channels(head, "Head")
    return write_bvh(tmp_path / "take.bvh", chans), a, rand, head


def test_bvh_round_trip_relative_to_root(bvh_case):
    path, a, _, _ = bvh_case
    d = pf.read_pose(path, "bvh", joint="Head", root="Spine")
    assert d.fps == 30.0
    np.testing.assert_allclose(d.angles, a, atol=TOL)


def test_bvh_default_root_is_world(bvh_case):
    path, _, rand, head = bvh_case
    world = rand["Hips"] @ rand["Spine"] @ rand["Neck"] @ head
    d = pf.read_pose(path, "bvh")
    ok = np.abs(matrix_to_euler(world)[:, 1]) < 85  # away from gimbal lock
    np.testing.assert_allclose(euler_to_matrix(d.angles), world, atol=1e-9)
    assert ok.any()


def test_bvh_forward_minus_z(bvh_case):
    """A character facing −z: turning it by 180° about y flips pitch and roll, keeps yaw."""
    path, a, _, _ = bvh_case
    d = pf.read_pose(path, "bvh", root="Spine", forward="-z")
    np.testing.assert_allclose(d.angles, a * [-1, 1, -1], atol=TOL)


def test_bvh_errors(bvh_case, tmp_path):
    path = bvh_case[0]
    with pytest.raises(PoseError, match=r"take\.bvh has no joint named 'head'.*Hips, Spine"):
        pf.read_pose(path, "bvh", joint="head")
    with pytest.raises(PoseError, match=r"root 'LeftUpLeg' is not an ancestor"):
        pf.read_pose(path, "bvh", root="LeftUpLeg")
    bad = tmp_path / "cut.bvh"
    bad.write_text(path.read_text()[:-400])
    with pytest.raises(PoseError, match=r"cut\.bvh.*truncated"):
        pf.read_pose(bad, "bvh")


def test_bvh_in_a_manifest(bvh_case):
    path, a, _, _ = bvh_case
    m = manifest_with(path.parent, {"path": path.name, "joint": "Head", "root": "Spine"},
                      len(a) / 30)
    corpus = load_manifest(m)
    rec = corpus["r1"]
    assert rec.pose_format == "bvh"           # inferred from .bvh
    angles, fps = rec.load_pose()
    np.testing.assert_allclose(angles, a, atol=TOL)
    bad = manifest_with(path.parent, {"path": path.name, "format": "bvh", "fps": 30}, len(a) / 30)
    with pytest.raises(ManifestError, match=r"'fps' do not apply to format 'bvh'"):
        load_manifest(bad)


# --------------------------------------------------------------------------- SMPL-X

@pytest.fixture
def smplx_case(tmp_path):
    n = 25
    a = planted(n, 7)
    r = np.random.default_rng(8)
    poses = r.normal(0, 0.4, (n, 55, 3))
    neck = Rotation.from_rotvec(poses[:, 12]).as_matrix()
    head = np.transpose(neck, (0, 2, 1)) @ R_project(a)
    poses[:, 15] = Rotation.from_matrix(head).as_rotvec()
    path = tmp_path / "beat.npz"
    np.savez(path, poses=poses.reshape(n, 165), mocap_frame_rate=np.array(30),
             betas=np.zeros(300), gender=np.array("neutral"), trans=np.zeros((n, 3)))
    return path, a, poses


def test_smplx_round_trip(smplx_case):
    path, a, poses = smplx_case
    d = pf.read_pose(path, "smplx-npz")
    assert d.fps == 30.0
    np.testing.assert_allclose(d.angles, a, atol=TOL)
    head_only = pf.read_pose(path, "smplx-npz", joints=[15])
    np.testing.assert_allclose(euler_to_matrix(head_only.angles),
                               Rotation.from_rotvec(poses[:, 15]).as_matrix(), atol=1e-9)


def test_smplx_errors(tmp_path):
    p = tmp_path / "noposes.npz"
    np.savez(p, trans=np.zeros((4, 3)))
    with pytest.raises(PoseError, match=r"noposes\.npz has no 'poses'.*trans"):
        pf.read_pose(p, "smplx-npz")
    q = tmp_path / "smplh.npz"
    np.savez(q, poses=np.zeros((4, 156)), mocap_frame_rate=30)
    with pytest.raises(PoseError, match=r"smplh\.npz: poses has shape \(4, 156\).*165"):
        pf.read_pose(q, "smplx-npz")
    r = tmp_path / "norate.npz"
    np.savez(r, poses=np.zeros((4, 165)))
    with pytest.raises(PoseError, match=r"norate\.npz has no 'mocap_frame_rate'.*fps"):
        pf.read_pose(r, "smplx-npz")
    assert pf.read_pose(r, "smplx-npz", fps=25).fps == 25.0
    with pytest.raises(PoseError, match=r"'nose', not an SMPL-X joint"):
        pf.read_pose(r, "smplx-npz", fps=25, joints=["neck", "nose"])
    s = tmp_path / "junk.npz"
    s.write_bytes(b"not a zip")
    with pytest.raises(PoseError, match=r"junk\.npz is not a readable npz"):
        pf.read_pose(s, "smplx-npz")


# --------------------------------------------------------------------------- Deep3DFaceRecon

def test_deep3dface_round_trip_and_axes(tmp_path):
    n = 12
    a = planted(n, 9)
    coeff = np.random.default_rng(10).normal(0, 1, (n, 257))
    coeff[:, 224:227] = np.deg2rad(a)
    p = tmp_path / "clip.mat"
    scipy.io.savemat(p, {"coeff": coeff.astype(np.float64), "transform_params": np.ones((n, 5))})
    d = pf.read_pose(p, "deep3dface-mat")
    assert d.fps == 30.0
    np.testing.assert_allclose(d.angles, a, atol=TOL)
    # Deep3DFaceRecon's own transform: shape_rotated = shape @ rot^T with rot = Rz·Ry·Rx
    # (scipy's intrinsic ZYX); a nose tip on +z must land where the project's R puts it.
    x, y, z = coeff[:, 224:227].T
    rot = Rotation.from_euler("ZYX", np.column_stack([z, y, x])).as_matrix()
    nose = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(nose @ np.transpose(rot, (0, 2, 1)),
                               euler_to_matrix(d.angles) @ nose, atol=1e-9)
    assert pf.read_pose(p, "deep3dface-mat", fps=25).fps == 25.0


def test_deep3dface_errors(tmp_path):
    p = tmp_path / "short.mat"
    scipy.io.savemat(p, {"coeff": np.zeros((5, 254))})
    with pytest.raises(PoseError, match=r"short\.mat: coeff has shape \(5, 254\).*257"):
        pf.read_pose(p, "deep3dface-mat")
    q = tmp_path / "other.mat"
    scipy.io.savemat(q, {"exp": np.zeros((5, 64))})
    with pytest.raises(PoseError, match=r"other\.mat has neither 'coeff'.*exp"):
        pf.read_pose(q, "deep3dface-mat")


STYLETALK = {"andrew_clip_1": 750, "andrew_clip_2": 810, "reagan_clip1": 780, "KristiNoem": 540}


def test_deep3dface_real_samples(shared_data, tmp_path):
    root = shared_data / "styletalk-samples"
    if not root.is_dir():
        pytest.skip("styletalk-samples absent")
    for clip, n in STYLETALK.items():
        d = pf.read_pose(root / "3DMM" / f"{clip}.mat", "deep3dface-mat")
        raw = np.rad2deg(scipy.io.loadmat(root / "3DMM" / f"{clip}.mat")["coeff"][:, 224:227])
        assert d.angles.shape == (n, 3) and d.fps == 30.0
        np.testing.assert_allclose(d.angles, raw, atol=1e-4)   # float32 file, small angles
        assert 0.5 < d.angles.std(axis=0).max() < 10            # README: std ≈ 1.5–6°
    # the real wav + mat pass a manifest (durations agree within 1 s)
    recs = [{"id": c, "split": s, "audio": str(root / "wav" / f"{c}.wav"),
             "pose": {"path": str(root / "3DMM" / f"{c}.mat"), "format": "deep3dface-mat"}}
            for c, s in (("andrew_clip_1", "train"), ("andrew_clip_2", "test"))]
    m = tmp_path / "andrew.yaml"
    m.write_text(yaml.safe_dump({"name": "andrew", "license": "MIT (styletalk samples)",
                                 "recordings": recs}))
    corpus = load_manifest(m)
    assert corpus["andrew_clip_2"].pose_n_frames == 810


def test_unknown_format_and_missing_file(tmp_path):
    with pytest.raises(PoseError, match=r"unknown pose format 'c3d'.*openface"):
        pf.read_pose(tmp_path / "x", "c3d")
    with pytest.raises(PoseError, match=r"gone\.bvh does not exist"):
        pf.read_pose(tmp_path / "gone.bvh", "bvh")


# --------------------------------------------------------------------------- the registry and floors

def test_corpus_layer_never_imports_features():
    """The corpus floor reads every format without importing features (nor render, nor demo)."""
    import subprocess
    import sys
    code = ("import sys, analysis.corpus.formats, analysis.corpus.manifest, analysis.corpus.bvh; "
            "bad = sorted(m for m in sys.modules if m.split('.')[:2] in "
            "(['analysis', 'features'], ['analysis', 'render'], ['analysis', 'demo'])); "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


class _HalfAngles(pf.PoseFormat):
    """A made-up format: a csv pose file whose angles are stored doubled."""

    name = "test-doubled"
    options = {"factor": 2.0}

    def read(self, path, *, factor=2.0):
        d = pf.read_pose(path, "csv")
        return pf.PoseData(d.angles / factor, d.fps, d.valid, ["halved"])


def test_register_pose_format_reaches_manifests(tmp_path):
    fmt = pf.register_pose_format(_HalfAngles())
    try:
        assert "test-doubled" in pf.POSE_FORMATS and "factor" in pf.OPTION_KEYS
        with pytest.raises(Exception, match="already registered"):
            pf.register_pose_format(_HalfAngles())
        n = 90
        a = planted(n, 11)
        np.savetxt(tmp_path / "p.csv", np.column_stack([np.arange(n) / 30, 2 * a]), delimiter=",",
                   fmt="%.6f", header="time,pitch,yaw,roll", comments="")
        m = manifest_with(tmp_path, {"path": "p.csv", "format": "test-doubled", "factor": 2},
                          n / 30)
        angles, fps = load_manifest(m)["r1"].load_pose()
        np.testing.assert_allclose(angles, a, atol=1e-6)
    finally:
        pf.FORMATS.pop(fmt.name)
    assert "test-doubled" not in pf.POSE_FORMATS


def test_parse_bvh_renumbers_parents_past_end_sites(tmp_path):
    """An End Site before a later branch must not shift that branch's parent indices."""
    text = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 3 Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
  JOINT Neck
  {
    OFFSET 0 20 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Head
    {
      OFFSET 0 8 0
      CHANNELS 3 Zrotation Xrotation Yrotation
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
0 0 0 0 0 0 0 0 0 0 0 10
0 0 0 0 0 0 0 0 0 0 0 20
"""
    p = tmp_path / "branch.bvh"
    p.write_text(text)
    bvh = parse_bvh(p)
    assert bvh.names == ["Hips", "Spine", "Neck", "Head"]
    assert [j.parent for j in bvh.joints] == [-1, 0, 0, 2]
    assert bvh.ancestry(3) == [3, 2, 0] and bvh.fps == 25.0
    d = pf.read_pose(p, "bvh", root="Neck")
    np.testing.assert_allclose(d.angles[:, 1], [10.0, 20.0], atol=1e-12)   # Yrotation = yaw
