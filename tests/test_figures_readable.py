"""Figures a reader need not decode (issue 22, item 9).

Oracles: branch names against planted trajectories of known shape (the demo's own gesture
generator, and hand-made ones); figure text read back from the matplotlib artists; the caption
box against the unlabelled frame; the systems table against the result dict it prints.
"""

from __future__ import annotations

import base64
import re

import numpy as np
import pytest

from analysis.core.errors import ParameterError
from analysis.demo.patterns import GESTURE_PATTERNS, gesture_shape
from analysis.plots import gesture_branch_names, motion_comparison, system_comparison

#: what each planted demo shape must be called (signs: +roll tilts the head to the speaker's
#: right; the demo's drift is +yaw (turn left) with −pitch (head up), 0.64 of the yaw)
PLANTED = {"nod": "nod", "shake": "shake", "tilt": "tilt right", "drift": "turn left + head up",
           "still": "still"}


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("n_states", [6, 10])
def test_branch_names_recover_planted_demo_shapes(seed, n_states):
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(GESTURE_PATTERNS))
    u = (np.arange(n_states) + 0.5) / n_states
    means = np.stack([rng.uniform(0.75, 1.25) * gesture_shape(int(g), u)
                      + rng.normal(0, 0.2, (n_states, 3)) for g in order])
    means = np.concatenate([means, rng.normal(0, 1, (len(order), n_states, 3))], axis=2)  # + velocities
    assert gesture_branch_names(means) == [PLANTED[GESTURE_PATTERNS[g]] for g in order]


def test_branch_names_follow_sign_and_shape():
    u = np.linspace(0, 1, 12)
    hump, wave = np.sin(np.pi * u), np.sin(4 * np.pi * u) * np.sin(np.pi * u)
    z = 0 * u

    def b(p, y, r):
        return np.stack([p, y, r], axis=1)

    means = [b(-6 * hump, z, z), b(z, -9 * hump, z), b(z, 9 * hump, z), b(7 * wave, z, z),
             b(z, z, 6 * wave), b(z, z, -5 * hump), b(z, 3 * wave, 8 * hump), b(6 * hump, z, z),
             b(5 * hump, z, z)]
    assert gesture_branch_names(means) == [
        "head up", "turn right", "turn left", "repeated nod", "rock", "tilt left",
        "tilt right", "nod", "nod 2"]  # 3° of yaw is < 0.5 of 8°: a plain tilt


def test_branch_names_read_a_model_and_reject_bad_means():
    class Model:  # what a fitted ParallelHMM exposes
        n_branches, n_states = 2, 4
        means_ = np.concatenate([np.tile([[0.0, 8.0, 0.0, 0.1, 0.1, 0.1]], (4, 1)) * [[1], [1], [1], [1]],
                                 np.zeros((4, 6))])

    assert gesture_branch_names(Model()) == ["turn left", "still"]
    with pytest.raises(ParameterError, match="means must have shape"):
        gesture_branch_names(np.zeros((3, 4, 2)))
    with pytest.raises(ParameterError, match="NaN"):
        gesture_branch_names(np.full((1, 2, 3), np.nan))


def _result():
    rng = np.random.default_rng(0)
    systems = ("joint_hmm", "shifted_prosody", "mean_pose", "prosody_classifier_shifted")
    metrics = ("euclidean", "mahalanobis", "cca", "cca_gap", "jerk", "velocity_hellinger",
               "frechet")
    return {"systems": {s: {m: {"mean": float(rng.uniform(0.1, 3)), "std": 0.1} for m in metrics}
                        for s in systems},
            "reference": {"original": {"cca": 0.321, "jerk": 100.0, "jerk_smoothed": 10.0}},
            "test": ["t1"], "n_draws": 2, "method": "sample"}


def test_system_figure_titles_say_what_and_in_which_unit():
    res = _result()
    fig = system_comparison(res, metrics=("euclidean", "mahalanobis", "cca", "velocity_hellinger",
                                          "frechet"))
    def snake(text):  # a snake_case word outside mathtext ($ε_e$ renders as a subscript)
        return re.search(r"[A-Za-z]+_[A-Za-z]+", re.sub(r"\$[^$]*\$", "", text))

    for ax in fig.axes:
        assert ax.get_title() and not snake(ax.get_title())
        assert "(" in ax.get_ylabel()  # a unit, or "unitless"
        assert not any(snake(t.get_text()) for t in ax.get_xticklabels())
    units = [ax.get_ylabel() for ax in fig.axes]
    assert "deg" in units[0] and "deg²" in units[4]
    cca = fig.axes[2]
    lines = [ln for ln in cca.get_lines() if np.allclose(ln.get_ydata(), 0.321)]
    assert lines, "the CCA panel marks the original's value"
    assert "0.321" in lines[0].get_label() and "original" in lines[0].get_label()
    assert not [ln for ax in fig.axes[:2] for ln in ax.get_lines() if ln.get_label().startswith("original")]


def test_synthesis_bands_have_a_legend_naming_the_patterns():
    t = np.arange(90)
    labels = np.where(t < 30, 0, np.where(t < 60, 2, 0))
    angles = np.zeros((90, 3))
    fig = motion_comparison(angles, angles, labels=labels, label_names=["nod", "shake", "tilt"])
    texts = [tx.get_text() for lg in fig.legends for tx in lg.get_texts()]
    assert texts == ["nod", "tilt"]  # the two patterns present, in label order
    assert "gesture pattern" in fig.legends[0].get_title().get_text()
    assert not motion_comparison(angles, angles).legends  # no bands, no band legend


def test_systems_table_has_systems_as_rows():
    from analysis.evaluation.report import format_table1
    from analysis.evaluation.table1 import METRICS

    res = _result()
    table = format_table1(res, "demo")
    block = table.split("## This run, with controls")[1].split("\n\n")[1].splitlines()
    header, rows = block[0], block[2:]
    # the first systems table: the distances and distribution metrics (the speech-timing ones
    # of issue 24 have a table of their own below it)
    cols = [m for m in METRICS if m in res["systems"]["joint_hmm"]]
    assert header.startswith("| system |") and header.count("|") == len(cols) + 2
    assert [r.split("|")[1].strip() for r in rows] == list(res["systems"]) + ["original"]
    jh = rows[0].split("|")[2:-1]
    assert jh[0].strip() == f"{res['systems']['joint_hmm']['euclidean']['mean']:.3f} ± 0.100"
    assert rows[-1].split("|")[2 + cols.index("cca")].strip() == "0.321"


@pytest.mark.parametrize("size, text", [((240, 180), "synthesised"), ((80, 60), "synthesised"),
                                        ((640, 480), "original")])
def test_video_caption_stays_inside_the_frame(size, text):
    from analysis.render.video import label_frame

    w, h = size
    rng = np.random.default_rng(1)
    frame = rng.integers(100, 160, (h, w, 3), dtype=np.uint8)
    out = label_frame(frame.copy(), text)
    v, u = np.nonzero((out != frame).any(axis=-1))
    assert u.size > 0
    margin = max(2, round(0.02 * h))
    assert u.min() >= margin and v.min() >= margin  # not glued to the edge
    assert u.max() <= w - 1 - margin and v.max() <= h - 1 - margin  # nor cut by it
    # the text itself (white) is drawn, inside its dark box
    assert (out[v, u] > 200).all(axis=-1).sum() > 10


def test_shown_displays_the_saved_png_without_drawing_again(tmp_path):
    """``plots.shown(fig)`` after ``save_figure``: IPython formats it as the saved file's bytes
    (the oracle: the file itself) and the figure is not drawn again (matplotlib's draw events
    counted); an unsaved figure, or one whose file is gone, is shown as the figure."""
    from IPython.core.formatters import DisplayFormatter
    from matplotlib.figure import Figure

    from analysis import plots

    fig = Figure(figsize=(3, 2))
    fig.add_subplot().plot([0, 1, 3])
    draws = []
    fig.canvas.mpl_connect("draw_event", lambda event: draws.append(event))
    assert plots.shown(fig) is fig  # not saved yet
    path = plots.save_figure(fig, tmp_path / "sub" / "f.png", dpi=80)
    assert len(draws) == 1
    data, _ = DisplayFormatter().format(plots.shown(fig))  # base64, as a notebook stores it
    assert base64.b64decode(data["image/png"]) == path.read_bytes() and len(draws) == 1
    path.unlink()
    assert plots.shown(fig) is fig
