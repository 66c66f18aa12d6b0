"""The A-B test folder from a smoke run: stimuli, answer key, sheets, page — and the page
driven end to end in real headless Chromium (answer every pair, export, compare with the clicks).

The video writer here is a stand-in (ffmpeg through imageio-ffmpeg, a 32×32 colour per frame)
so that these tests do not depend on the 3-D head; the package's default writer is
:func:`analysis.render.to_video`.
"""

from __future__ import annotations

import csv
import json
import re
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from analysis.__main__ import main
from analysis.abtest import stimuli as stimuli_mod
from analysis.abtest.table2 import analyse
from analysis.abtest.build import build_abtest, load_run_systems
from analysis.abtest.protocol import equal_segments
from analysis.abtest.sheets import read_answer_key, read_responses
from analysis.core.errors import ABTestError
from analysis.core.layout import ABTestLayout, RunLayout

CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
COUNTS = {"n_drawn": 3, "n_startup": 1, "n_identical": 3}


class StandInWriter:
    """Writes a tiny real mp4 (one flat colour per frame from the angles) and records calls."""

    def __init__(self):
        self.calls = []

    def __call__(self, angles, path, audio=None, fps=30):
        import imageio_ffmpeg
        from analysis.corpus.io import read_wav

        x, sr = read_wav(audio)[:2]
        self.calls.append({"angles": np.array(angles), "path": Path(path), "audio": x, "sr": sr})
        gen = imageio_ffmpeg.write_frames(str(path), (32, 32), fps=fps, codec="libx264",
                                          pix_fmt_out="yuv420p", audio_path=str(audio),
                                          audio_codec="aac", macro_block_size=16,
                                          ffmpeg_log_level="error")
        gen.send(None)
        for a in angles:
            gen.send(np.full((32, 32, 3), np.clip(128 + 4 * np.asarray(a), 0, 255), np.uint8))
        gen.close()


@pytest.fixture(scope="module")
def smoke_run(demo_run):
    """The session's shared smoke demo run (tests/conftest.py): read, never written here."""
    return demo_run["run"]


@pytest.fixture(scope="module")
def systems(smoke_run):
    return load_run_systems(smoke_run)


@pytest.fixture(scope="module")
def built(smoke_run, systems, tmp_path_factory):
    writer = StandInWriter()
    segs = equal_segments([("story4", systems["durations"]["story4"])], n_segments=5, segment_s=2.0)
    out = build_abtest(smoke_run, 3, out=tmp_path_factory.mktemp("built") / "abtest", seed=7,
                       segments=segs, writer=writer, systems=systems, **COUNTS)
    return out, writer, segs


def test_folder_contents(built):
    out, writer, segs = built
    folder = ABTestLayout(out)
    for f in (folder.page, folder.answer_key, folder.stimuli_key, folder.segments, folder.build,
              folder.sheet_html("s01"), folder.sheet_csv("s03")):
        assert f.is_file(), f
    key = read_answer_key(folder.answer_key)
    assert len(key) == 3 * (3 * 3 + 1 + 3)
    assert not list(out.parent.glob(".abtest.partial-*"))


def test_stimuli_rendered_once_and_match_the_systems(built, systems):
    out, writer, segs = built
    folder = ABTestLayout(out)
    key = read_answer_key(folder.answer_key)
    needed = {(p.segment, s) for p in key for s in (p.system_a, p.system_b)}
    assert len(writer.calls) == len(needed) == len(list(folder.stimuli_dir.glob("*.mp4")))
    with folder.stimuli_key.open() as fh:
        rows = list(csv.DictReader(fh))
    x, sr = systems["audio"]["story4"]
    seg = {s.id: s for s in segs}
    assert len(rows) == len(writer.calls)
    for call, r in zip(writer.calls, rows):  # rendered in the stimuli key's order
        assert (out / r["file"]).is_file() and r["file"].startswith("page/stimuli/")
        f0, f1 = seg[r["segment"]].frames(30.0)
        truth = systems["angles"][r["system"]]["story4"][f0:f1]
        np.testing.assert_array_equal(call["angles"], truth)  # the right system's frames
        a0 = int(round(f0 * sr / 30))
        assert call["audio"].size == (f1 - f0) * sr // 30  # picture and sound the same length
        np.testing.assert_allclose(call["audio"], x[a0:a0 + call["audio"].size], atol=2 / 32767)
    # original is the recording's own pose; the two synthesised systems differ
    a = systems["angles"]
    assert not np.allclose(a["joint_hmm"]["story4"][:290], a["iohmm"]["story4"][:290])


def test_iohmm_motion_shares_notebook_04_draws(smoke_run, systems):
    """Same seed as notebook 04's joint_hmm motion: with joint_hmm labels it reproduces the csv."""
    from analysis.corpus.io import read_pose_csv
    from analysis.corpus.manifest import load_manifest
    from analysis.models.bundle import ModelBundle
    from analysis.synthesis.generate import synthesize
    import yaml

    files = RunLayout(smoke_run)
    params = yaml.safe_load(files.params.read_text())
    rec = load_manifest(params["manifest"])["story4"]
    m = synthesize(rec.audio_path, ModelBundle.load(files.models_dir),
                   rng=np.random.default_rng([0, 0]), system="joint_hmm")
    np.testing.assert_allclose(m.angles, read_pose_csv(files.synthesis_csv("story4"))[0],
                               atol=1e-3)


def test_page_and_sheets_reveal_no_system(built):
    out, _, _ = built
    folder = ABTestLayout(out)
    for f in [folder.page, *folder.sheets_dir.iterdir()]:
        text = f.read_text()
        for secret in ("original", "joint_hmm", "iohmm", "seg0", "identical"):
            assert secret not in text, (f, secret)


def test_never_overwrites(built, smoke_run, systems):
    out, _, segs = built
    before = ABTestLayout(out).answer_key.read_bytes()
    with pytest.raises(ABTestError, match="exists"):
        build_abtest(smoke_run, 3, out=out, segments=segs, writer=StandInWriter(),
                     systems=systems, **COUNTS)
    assert ABTestLayout(out).answer_key.read_bytes() == before


def test_failed_build_leaves_nothing(smoke_run, systems, tmp_path):
    def broken(angles, path, audio=None, fps=30):
        raise RuntimeError("encoder crashed")
    segs = equal_segments([("story4", 10.0)], n_segments=5, segment_s=2.0)
    with pytest.raises(RuntimeError):
        build_abtest(smoke_run, 1, out=tmp_path / "ab", segments=segs, writer=broken,
                     systems=systems, **COUNTS)
    assert list(tmp_path.iterdir()) == []


def test_incomplete_runs_are_clear_errors(smoke_run, tmp_path, capsys):
    run, done = RunLayout(tmp_path / "run"), RunLayout(smoke_run)
    run.root.mkdir()
    args = ["abtest", "build", "--run", str(run.root), "--subjects", "2"]
    assert main(args) == 2 and "params.yaml missing" in capsys.readouterr().err
    shutil.copy(done.params, run.params)
    assert main(args) == 2 and "models" in capsys.readouterr().err
    for sub in ("models_dir", "features_dir"):
        shutil.copytree(getattr(done, sub), getattr(run, sub))
    assert main(args) == 2
    assert "synthesis/story4.csv is missing: run notebook 04" in capsys.readouterr().err
    assert main(["abtest", "build", "--run", str(tmp_path / "nope"), "--subjects", "2"]) == 2
    assert not run.abtest_dir.exists()


def test_default_stimulus_size_follows_the_runs_smoke_flag(smoke_run, tmp_path):
    """640x480 for a run made without --smoke (its params.yaml says so) and for a folder without
    params.yaml; 160x120 (notebook 06's smoke size) for a smoke run."""
    import yaml

    from analysis.abtest.build import default_size

    assert default_size(smoke_run) == (160, 120)
    run = RunLayout(tmp_path / "run")
    run.root.mkdir()
    assert default_size(run.root) == (640, 480)
    params = yaml.safe_load(RunLayout(smoke_run).params.read_text())
    assert params["smoke"] is True
    run.params.write_text(yaml.safe_dump({**params, "smoke": False}))
    assert default_size(run.root) == (640, 480)


def test_cli_build_with_pause_segments_and_hand_made_list(smoke_run, tmp_path, monkeypatch, capsys):
    writer = StandInWriter()
    monkeypatch.setattr(stimuli_mod, "default_writer", lambda: writer)
    # the smoke test recording has one detected pause: 2 pieces of ≈ 5 s
    assert main(["abtest", "build", "--run", str(smoke_run), "--subjects", "2", "--out",
                 str(tmp_path / "p"), "--n-segments", "2", "--segment-s", "5", "--n-drawn", "2",
                 "--n-startup", "0", "--n-identical", "1"]) == 0
    segs = ABTestLayout(tmp_path / "p").segments.read_text().splitlines()
    assert len(segs) == 3 and segs[1].startswith("seg01,story4,0.0000,")
    # no --size on a smoke run: notebook 06's smoke size, recorded
    assert json.loads(ABTestLayout(tmp_path / "p").build.read_text())["size"] == [160, 120]
    table = tmp_path / "segs.csv"
    table.write_text("recording,start_s,stop_s\n" + "".join(
        f"story4,{2 * k},{2 * k + 2}\n" for k in range(4)))
    assert main(["abtest", "build", "--run", str(smoke_run), "--subjects", "1", "--out",
                 str(tmp_path / "h"), "--segments", str(table), "--n-drawn", "3",
                 "--n-startup", "1", "--size", "320x240"]) == 0
    assert len(read_answer_key(ABTestLayout(tmp_path / "h").answer_key)) == 13
    assert json.loads(ABTestLayout(tmp_path / "h").build.read_text())["size"] == [320, 240]
    assert main(["abtest", "build", "--run", str(smoke_run), "--subjects", "1", "--out",
                 str(tmp_path / "x"), "--n-segments", "15"]) == 2
    assert "n_segments=15" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# the page in real headless Chromium


@pytest.fixture(scope="module")
def chrome():
    if not (CHROMIUM.is_file() and CHROMEDRIVER.is_file()):
        pytest.skip("Chromium is not installed (apt-get install chromium chromium-driver; "
                    ".ci/run does this)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile, downloads = tempfile.mkdtemp(), tempfile.mkdtemp()
    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--autoplay-policy=no-user-gesture-required", f"--user-data-dir={profile}"):
        opts.add_argument(flag)
    opts.add_experimental_option("prefs", {"download.default_directory": downloads,
                                           "download.prompt_for_download": False})
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    driver.downloads = Path(downloads)
    yield driver
    driver.quit()
    shutil.rmtree(profile, ignore_errors=True)
    shutil.rmtree(downloads, ignore_errors=True)


def _wait_for(path: Path, timeout: float = 10.0) -> Path:
    t = time.monotonic()
    while not path.is_file() or path.stat().st_size == 0:
        if time.monotonic() - t > timeout:
            raise AssertionError(f"{path.name} was not downloaded")
        time.sleep(0.1)
    return path


def _fast(chrome):
    """Play every clip at 16× (Chromium's cap) so that a test watches 13 pairs in seconds; the
    page's gate still waits for both clips' ``ended``."""
    chrome.execute_script("for (const v of [videoA, videoB]) { v.defaultPlaybackRate = 16; "
                          "v.playbackRate = 16; }")


def _wait_until_open(chrome, timeout: float = 20.0):
    t0 = time.monotonic()
    while chrome.execute_script("return document.getElementById('score0').disabled"):
        assert time.monotonic() - t0 < timeout, chrome.execute_script(
            "return [document.getElementById('gate').textContent, videoA.ended, videoB.ended, videoA.currentTime]")
        time.sleep(0.05)


def test_chromium_end_to_end(chrome, built):
    from selenium.webdriver.common.by import By

    out, _, _ = built
    folder = ABTestLayout(out)
    key = read_answer_key(folder.answer_key)
    mine = [p for p in key if p.subject == "s02"]
    files = {Path(r["file"]).name: r for r in csv.DictReader(folder.stimuli_key.open())}
    clicks = {p.pair: int(s) for p, s in zip(mine, np.random.default_rng(3).integers(-2, 3, len(mine)))}
    chrome.get(folder.page.resolve().as_uri() + "#s02")
    chrome.find_element(By.ID, "begin").click()
    # the pair plays A, then B: B starts once A has ended
    t0 = time.monotonic()
    state = "return [videoA.ended, videoB.currentTime, videoB.paused, videoA.duration]"
    while not (chrome.execute_script(state)[0] and chrome.execute_script(state)[1] > 0):
        assert time.monotonic() - t0 < 20, chrome.execute_script(state)
        time.sleep(0.2)
    _fast(chrome)
    for n, p in enumerate(mine):
        if n == 5:  # a reload keeps the answers and resumes at the first unanswered pair
            chrome.refresh()
            _fast(chrome)
            chrome.find_element(By.ID, "begin").click()
        _wait_until_open(chrome)
        assert chrome.find_element(By.ID, "progress").text.startswith(f"Pair {p.pair} of {len(mine)}")
        # the page shows this pair's stimuli, A and B as the key says
        srcs = [chrome.find_element(By.ID, f"video{w}").get_attribute("src") for w in "AB"]
        shown = [(files[s.rsplit("/", 1)[1]]["segment"], files[s.rsplit("/", 1)[1]]["system"])
                 for s in srcs]
        assert shown == [(p.segment, p.system_a), (p.segment, p.system_b)]
        chrome.find_element(By.ID, f"score{clicks[p.pair]}").click()
        chrome.find_element(By.ID, "next").click()
    assert "all pairs answered" in chrome.find_element(By.ID, "done").text
    chrome.find_element(By.ID, "exportCsv").click()
    chrome.find_element(By.ID, "exportJson").click()
    got_csv = read_responses(_wait_for(chrome.downloads / "responses_s02.csv"))
    got_json = read_responses(_wait_for(chrome.downloads / "responses_s02.json"))
    expected = [("s02", n, s) for n, s in sorted(clicks.items())]
    assert [(r.subject, r.pair, r.score) for r in got_csv] == expected
    assert [(r.subject, r.pair, r.score) for r in got_json] == expected
    res = analyse(got_csv, key, n_boot=200)  # the export is what the analysis reads
    assert res["subjects"] == ["s02"]


def test_chromium_answers_open_only_after_both_clips_played_to_their_end(chrome, built):
    """At normal speed: clicking an answer before clip B has ended does nothing; replaying A
    alone does not open them; once A and B have both ended (``ended`` events), they open."""
    from selenium.webdriver.common.by import By

    folder = ABTestLayout(built[0])
    chrome.execute_script("localStorage.clear()")
    chrome.get(folder.page.resolve().as_uri() + "#s03")
    chrome.execute_script("localStorage.clear()")
    chrome.refresh()
    chrome.find_element(By.ID, "begin").click()
    state = ("return {a: videoA.ended, b: videoB.ended, bt: videoB.currentTime, "
             "dis: [...document.querySelectorAll('#scale button')].map(b => b.disabled), "
             "gate: document.getElementById('gate').textContent, next: document.getElementById('next').disabled}")
    s = chrome.execute_script(state)
    assert all(s["dis"]) and s["next"] and "Watch both clips" in s["gate"]
    chrome.find_element(By.ID, "score1").click()  # too early: nothing recorded
    assert chrome.execute_script("return Object.keys(answers).length") == 0
    t0 = time.monotonic()
    while not chrome.execute_script(state)["a"]:  # A plays to its end, then B starts
        assert time.monotonic() - t0 < 20
        time.sleep(0.05)
    s = chrome.execute_script(state)
    if not s["b"]:  # B is playing or about to: still closed, and a replay of A does not open it
        assert all(s["dis"]) and "clip B" in s["gate"]
        chrome.find_element(By.ID, "playA").click()
        assert all(chrome.execute_script(state)["dis"])
        chrome.find_element(By.ID, "playB").click()
    while not chrome.execute_script(state)["b"]:
        assert time.monotonic() - t0 < 40
        time.sleep(0.05)
    s = chrome.execute_script(state)
    assert not any(s["dis"]) and s["gate"] == ""
    chrome.find_element(By.ID, "score1").click()
    assert chrome.execute_script("return answers") == {"1": 1}
    assert not chrome.execute_script(state)["next"]
    chrome.find_element(By.ID, "next").click()  # the next pair starts closed again
    assert all(chrome.execute_script(state)["dis"])
    chrome.find_element(By.ID, "prev").click()  # an answered pair stays open
    assert not any(chrome.execute_script(state)["dis"])


class LeakyWriter(StandInWriter):
    """A writer that tags its mp4 with what a subject must not see (title, comment, a stream
    tag): the build must strip them."""

    def __call__(self, angles, path, audio=None, fps=30):
        import imageio_ffmpeg

        self.calls.append({"path": Path(path)})
        gen = imageio_ffmpeg.write_frames(
            str(path), (32, 32), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
            audio_path=str(audio), audio_codec="aac", macro_block_size=16,
            ffmpeg_log_level="error",
            output_params=["-metadata", "title=joint_hmm original iohmm",
                           "-metadata", "comment=seg01 story4", "-metadata:s:v:0",
                           "title=iohmm", "-metadata:s:a:0", "title=original"])
        gen.send(None)
        for a in angles:
            gen.send(np.full((32, 32, 3), np.clip(128 + 4 * np.asarray(a), 0, 255), np.uint8))
        gen.close()


#: What a subject must not learn from anything in page/: systems, segments, recordings, runs.
SECRETS = ("original", "joint", "iohmm", "gamma", "seg0", "story", "identical", "smoke",
           "answer_key", "stimuli_key")


def _ffmpeg_tags(path: Path) -> str:
    """Every metadata line the bundled ffmpeg reports for ``path`` (global and per stream)."""
    import subprocess

    import imageio_ffmpeg

    r = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(path)],
                       capture_output=True, text=True)
    return r.stderr.replace(str(path), "<file>")


def test_page_bundle_names_no_system_and_key_lives_apart(smoke_run, systems, tmp_path):
    segs = equal_segments([("story4", systems["durations"]["story4"])], n_segments=5,
                          segment_s=1.0)
    leaky = LeakyWriter()
    out = build_abtest(smoke_run, 2, out=tmp_path / "abtest", seed=3, segments=segs,
                       writer=leaky, systems=systems, **COUNTS)
    folder = ABTestLayout(out)
    page_files = sorted(p.relative_to(folder.page_dir).as_posix()
                        for p in folder.page_dir.rglob("*") if p.is_file())
    assert page_files[0] == "index.html" and len(page_files) == len(leaky.calls) + 1
    clips = page_files[1:]
    assert all(re.fullmatch(r"stimuli/\d{3}\.mp4", f) for f in clips), page_files
    for f in (folder.answer_key, folder.stimuli_key, folder.segments, folder.build):
        assert f.is_file() and folder.key_dir in f.parents  # the experimenter's, apart
    source = folder.page.read_text().lower()
    tags = {f: _ffmpeg_tags(folder.page_dir / f) for f in clips}
    raw = {f: (folder.page_dir / f).read_bytes().lower() for f in clips}
    for secret in SECRETS:
        assert secret not in source, secret
        assert secret not in " ".join(page_files), secret
        for f in tags:
            assert secret not in tags[f].lower(), (f, secret, tags[f])
            assert secret.encode() not in raw[f], (f, secret)
    assert "title" not in " ".join(tags.values()).lower()
    # the leaky writer's tags really were there before the build stripped them
    probe = tmp_path / "leak.mp4"
    leaky(np.zeros((30, 3)), probe, audio=next((smoke_run.parent.parent / "data").rglob(
        "story4.wav")))
    assert "title           : joint_hmm" in _ffmpeg_tags(probe)
    # the same clips: stripping changed no frame count (stimuli key ↔ the files)
    from analysis.render import probe_video
    for r in csv.DictReader(folder.stimuli_key.open()):
        assert probe_video(out / r["file"])["n_frames"] == int(r["n_frames"]) == 30


# --------------------------------------------------------------------------------------------
# notebook 06 in smoke mode, with the real 3-D head (analysis.render.to_video)


def test_notebook_06_smoke(smoke_run, tmp_path):
    from analysis.workflow.notebook_runner import execute_notebook
    from analysis.render import probe_video

    run = tmp_path / "run"  # notebook 06 writes into its run: a copy of the shared one
    shutil.copytree(smoke_run, run)
    nb = execute_notebook("06_ab_test", tmp_path, {"run_dir": str(run), "smoke": True,
                                                   "seed": 1}, progress_bar=False)
    files = RunLayout(run)
    out = ABTestLayout(files.abtest_dir)
    key = read_answer_key(out.answer_key)
    assert len(key) == 3 * (3 * 2 + 1 + 1) and out.page.is_file()
    rows = list(csv.DictReader(out.stimuli_key.open()))
    assert len(rows) == len({(p.segment, s) for p in key for s in (p.system_a, p.system_b)})
    for r in rows:  # every stimulus: the segment's frames with its speech muxed in
        info = probe_video(out.root / r["file"])
        assert info["n_frames"] == int(r["n_frames"]) == 30 and info["has_audio"]
        assert info["audio_duration"] == pytest.approx(1.0, abs=1 / 30 + 0.03)
    rec = json.loads(files.abtest_simulated.read_text())
    assert rec["simulated"] is True and rec["folder"] == "abtest"
    assert set(rec["table2"]["pooled"]) == {"original-joint_hmm", "original-iohmm",
                                            "joint_hmm-iohmm", "identical"}
    assert rec["table2"]["pooled"]["original-iohmm"]["n"] == 3 * 2
    assert "SIMULATED" in files.table2_simulated.read_text()
    cells = json.loads(nb.read_text())["cells"]
    assert any("image/png" in o.get("data", {}) for c in cells for o in c.get("outputs", []))
    assert files.figure("abtest_simulated_scores.png").is_file()


def test_notebook_06_outside_smoke_mode_derives_the_counts_from_the_speech(smoke_run, systems,
                                                                          tmp_path):
    """``smoke=False`` with the counts left ``None``: the segments are cut at the detected pauses
    with the counts ``abtest build`` would derive (the 10 s smoke story: no length ≥ 4 s gives 8
    pieces, so every piece is a segment and each subject sees them all — a brute force over the
    target lengths is the oracle), printed, and used for the sheets. Small videos: the cost is
    the counts, not the rendering."""
    from analysis.abtest.protocol import MIN_SEGMENT_S, cut_at_pauses
    from analysis.workflow.notebook_runner import execute_notebook

    run = tmp_path / "run"
    shutil.copytree(smoke_run, run)
    nb = execute_notebook("06_ab_test", tmp_path, {"run_dir": str(run), "smoke": False,
                                                   "n_subjects": 2, "width": 96, "height": 64,
                                                   "n_boot": 200}, progress_bar=False,
                         figures=False)  # the counts only: the figures are the smoke test's
    utt, dur = systems["utterances"]["story4"], systems["durations"]["story4"]
    mids = 0.5 * (utt[:-1, 1] + utt[1:, 0])
    grid = np.arange(12.0, MIN_SEGMENT_S - 1e-9, -0.5)
    n_pieces = {s: len(cut_at_pauses(mids, dur, segment_s=s)) for s in grid}
    most = max(n_pieces.values())
    assert 1 < most < 8
    expect_s = next(s for s in grid if n_pieces[s] >= most)  # no length gives most + 3 here
    assert max(n_pieces.values()) < most + 3
    rec = json.loads(RunLayout(run).abtest_simulated.read_text())
    assert rec["counts"] == {"n_segments": most, "segment_s": expect_s, "n_drawn": most,
                             "derived": ["n_segments", "segment_s", "n_drawn"]}
    out = ABTestLayout(RunLayout(run).abtest_dir)
    cut = cut_at_pauses(mids, dur, segment_s=expect_s)
    rows = out.segments.read_text().splitlines()[1:]
    got = [float(v) for r in rows for v in r.split(",")[2:]]
    assert got == pytest.approx([t for piece in cut for t in piece], abs=1e-4)
    key = read_answer_key(out.answer_key)
    assert len(key) == 2 * (3 * most + 3 + 3)
    printed = "".join("".join(o.get("text", "")) for c in json.loads(nb.read_text())["cells"]
                      for o in c.get("outputs", []))
    assert f"derived: --segment-s {expect_s:g} --n-segments {most} --n-drawn {most}" in printed
    assert "not the paper's protocol" in printed


def test_the_iohmm_slot_can_show_another_registered_system(smoke_run, systems):
    """``baseline=``: any system of the registry in the IOHMM's slot (issue 24), same seeds;
    the other slots are unchanged and build.json's motion parameters name it."""
    still = load_run_systems(smoke_run, baseline="mean_pose")
    assert still["params"]["baseline_system"] == "mean_pose"
    a = still["angles"]["iohmm"]["story4"]
    np.testing.assert_allclose(a, np.broadcast_to(a[0], a.shape))     # a motionless head
    np.testing.assert_array_equal(still["angles"]["joint_hmm"]["story4"],
                                  systems["angles"]["joint_hmm"]["story4"])
    net = load_run_systems(smoke_run, baseline="neural")   # notebook 05b trained it
    assert net["angles"]["iohmm"]["story4"].shape == systems["angles"]["iohmm"]["story4"].shape
    assert not np.allclose(net["angles"]["iohmm"]["story4"], systems["angles"]["iohmm"]["story4"])
