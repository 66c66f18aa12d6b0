"""Single-joint BVH export and the strict reader."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.core.errors import ParameterError, PoseError
from analysis.corpus.bvh import read_bvh, write_bvh
from analysis.core.rotations import euler_to_matrix


def test_exact_file_layout(tmp_path):
    p = write_bvh(tmp_path / "m.bvh", [[0.0, 0.0, 0.0], [1.5, -2.0, 0.25]], fps=30.0)
    assert p.read_text() == (
        "HIERARCHY\nROOT Head\n{\n\tOFFSET 0.000000 0.000000 0.000000\n"
        "\tCHANNELS 3 Zrotation Yrotation Xrotation\n\tEnd Site\n\t{\n"
        "\t\tOFFSET 0.000000 10.000000 0.000000\n\t}\n}\nMOTION\nFrames: 2\n"
        "Frame Time: 0.03333333333\n0.000000 0.000000 0.000000\n0.250000 -2.000000 1.500000\n"
    )


def test_round_trip(tmp_path, rng):
    angles = rng.uniform(-60, 60, size=(450, 3))
    write_bvh(tmp_path / "a.bvh", angles, fps=25.0)
    back, fps = read_bvh(tmp_path / "a.bvh")
    assert back.shape == (450, 3)
    assert fps == pytest.approx(25.0, rel=1e-9)
    np.testing.assert_allclose(back, angles, atol=5e-7)
    _, fps30 = read_bvh(write_bvh(tmp_path / "b.bvh", angles[:3]))
    assert fps30 == pytest.approx(30.0, rel=1e-9)


def test_channel_order_reproduces_the_rotation(tmp_path):
    # applying the file's channels in listed order (BVH semantics) gives R = Rz·Ry·Rx
    angles = np.array([[20.0, -35.0, 10.0]])
    p = write_bvh(tmp_path / "r.bvh", angles)
    line = p.read_text().splitlines()[-1].split()
    channels = p.read_text().splitlines()[4].split()[2:]
    R = np.eye(3)
    for name, value in zip(channels, map(float, line)):
        axis = "XYZ".index(name[0])
        e = np.zeros(3)
        e[axis] = value
        R = R @ euler_to_matrix(e)  # elementary rotation about that axis
    np.testing.assert_allclose(R, euler_to_matrix(angles[0]), atol=1e-9)


def test_never_overwrites_unless_told(tmp_path):
    p = write_bvh(tmp_path / "x.bvh", np.zeros((3, 3)))
    before = p.read_text()
    with pytest.raises(ParameterError, match="already exists.*overwrite=True"):
        write_bvh(p, np.ones((5, 3)))
    assert p.read_text() == before
    write_bvh(p, np.ones((5, 3)), overwrite=True)
    assert read_bvh(p)[0].shape == (5, 3)
    assert sorted(f.name for f in tmp_path.iterdir()) == ["x.bvh"]  # no temp files left


def test_write_bad_input(tmp_path):
    with pytest.raises(ParameterError, match=r"shape \(n_frames >= 1, 3\)"):
        write_bvh(tmp_path / "a.bvh", np.zeros((4, 2)))
    with pytest.raises(ParameterError, match="NaN"):
        write_bvh(tmp_path / "a.bvh", np.full((4, 3), np.nan))
    with pytest.raises(ParameterError, match="joint='my head'"):
        write_bvh(tmp_path / "a.bvh", np.zeros((4, 3)), joint="my head")
    assert not (tmp_path / "a.bvh").exists()


def test_reader_is_strict(tmp_path):
    good = write_bvh(tmp_path / "g.bvh", np.zeros((3, 3))).read_text()
    cases = {
        "frames": (good.replace("Frames: 3", "Frames: 4"), "Frames: 4 but 3 motion lines"),
        "channels": (good.replace("Zrotation Yrotation Xrotation", "Xrotation Yrotation Zrotation"),
                     "CHANNELS 3 Zrotation"),
        "values": (good.rstrip("\n") + " 1.0\n", "malformed motion line|3 finite numbers"),
        "header": (good.replace("HIERARCHY", "HIERARCHX"), "HIERARCHY"),
        "time": (good.replace("Frame Time: 0.03333333333", "Frame Time: 0"), "Frame Time > 0"),
    }
    for name, (text, msg) in cases.items():
        p = tmp_path / f"{name}.bvh"
        p.write_text(text)
        with pytest.raises(PoseError, match=msg):
            read_bvh(p)
    with pytest.raises(PoseError, match="no such BVH file"):
        read_bvh(tmp_path / "missing.bvh")
