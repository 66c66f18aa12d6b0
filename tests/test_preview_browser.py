"""The interactive 3-D preview in a live JupyterLab, in headless Chromium (issue 22, item 12).

A notebook calling ``preview(angles, interactive=True)`` is run in JupyterLab (this venv's
kernel, this checkout's ``analysis``); the test checks that the output shows the trame iframe
with the rendered head, then drags the view's time slider and checks that (a) the rendered
head changes and (b) the kernel's head actor now has the pose of the motion at a later time
(read back from the kernel: the oracle is the motion itself, a pure pitch of known size).

Bounded: every wait has a deadline, the whole test takes ~45 s on the shared 2-core box
(JupyterLab start ~10 s, kernel + trame ~20 s, view and drag ~15 s). Skipped without Debian's
chromium / chromium-driver.
"""

from __future__ import annotations

import io
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
SRC = Path(__file__).resolve().parents[1] / "src"

#: the notebook's motion: a pure pitch 25 · sin(π t / 2) over 2 s (0° at t = 0, 25° at 1 s)
CELL = ("import numpy as np\nfrom analysis.render import preview\nt = np.arange(60) / 30\n"
        "angles = np.stack([25 * np.sin(np.pi * t / 2), 0 * t, 0 * t], axis=1)\n"
        "fig = preview(angles, n_key=2, size=(96, 72), interactive=True)")
#: run in the kernel: the pitch of the head actor's matrix (R[2, 1] = cos(yaw) sin(pitch))
PROBE = ("import numpy as _np, pyvista.plotting.plotter as _p\n"
         "_pl = list(_p._ALL_PLOTTERS.values())[-1]\n"
         "_m = _np.asarray([a for a in _pl.renderer.actors.values()][0].user_matrix)\n"
         "print(float(_np.degrees(_np.arcsin(_m[2, 1]))))")

_RUN = """
const [code, done] = [arguments[0], arguments[arguments.length - 1]];
(async () => {
  for (let i = 0; i < 300; i++) {
    // the notebook: the shell's current widget follows the window's focus, which a headless
    // Chromium may not have (Debian's 150 did not: currentWidget stayed null, while the notebook
    // tracker that notebook:run-all-cells reads had the notebook), so the main area's notebook
    const app = window.jupyterapp;
    const w = app && (app.shell.currentWidget
                      || Array.from(app.shell.widgets('main')).find((x) => x.sessionContext));
    const k = w && w.sessionContext && w.sessionContext.session && w.sessionContext.session.kernel;
    if (k && k.connectionStatus === 'connected') {
      await w.sessionContext.ready;
      if (code === null) { await window.jupyterapp.commands.execute('notebook:run-all-cells'); return 'ran'; }
      let out = '';
      const f = k.requestExecute({code});
      f.onIOPub = (msg) => { if (msg.header.msg_type === 'stream') out += msg.content.text; };
      await f.done;
      return out;
    }
    await new Promise(r => setTimeout(r, 200));
  }
  return 'no kernel';
})().then(done, (e) => done('error ' + e));
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _until(what, deadline: float, message: str):
    while time.monotonic() < deadline:
        got = what()
        if got is not None and got is not False and (not isinstance(got, list) or got):
            return got
        time.sleep(0.3)
    raise AssertionError(message)


@pytest.fixture()
def lab(tmp_path):
    """JupyterLab on a free port, serving one notebook; yields (url, process)."""
    if not (CHROMIUM.is_file() and CHROMEDRIVER.is_file()):
        pytest.skip("Chromium is not installed (apt-get install chromium chromium-driver)")
    nb = {"cells": [{"cell_type": "code", "execution_count": None, "id": "live", "metadata": {},
                     "outputs": [], "source": CELL}],
          "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3",
                                      "language": "python"}},
          "nbformat": 4, "nbformat_minor": 5}
    (tmp_path / "live.ipynb").write_text(json.dumps(nb))
    port, token = _free_port(), secrets.token_hex(8)
    env = {k: v for k, v in os.environ.items() if k != "ANALYSIS_BATCH"}  # a live kernel
    env["PYTHONPATH"] = os.pathsep.join([str(SRC)] + [p for p in [env.get("PYTHONPATH")] if p])
    env["JUPYTER_CONFIG_DIR"] = str(tmp_path / "config")  # no user settings, no news prompt
    log = open(tmp_path / "lab.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "jupyterlab", "--no-browser", "--allow-root",
                             "--ServerApp.ip=127.0.0.1", f"--port={port}",
                             f"--IdentityProvider.token={token}",
                             "--LabApp.expose_app_in_browser=True",
                             f"--ServerApp.root_dir={tmp_path}"],
                            env=env, stdout=log, stderr=subprocess.STDOUT)

    def up():
        try:
            socket.create_connection(("127.0.0.1", port), 0.5).close()
            return True
        except OSError:
            return proc.poll() is not None

    try:
        _until(up, time.monotonic() + 60, "JupyterLab did not start in 60 s")
        assert proc.poll() is None, (tmp_path / "lab.log").read_text()[-2000:]
        yield f"http://127.0.0.1:{port}/lab/tree/live.ipynb?token={token}", proc
    finally:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()


@pytest.fixture()
def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp()
    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                 "--window-size=1200,1000", "--no-first-run", f"--user-data-dir={profile}"):
        opts.add_argument(flag)
    driver = webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)
    driver.set_script_timeout(150)
    yield driver
    driver.quit()
    shutil.rmtree(profile, ignore_errors=True)


def test_live_kernel_shows_the_3d_view_and_its_slider_turns_the_head(lab, browser):
    from PIL import Image
    from selenium.webdriver import ActionChains
    from selenium.webdriver.common.by import By

    url, _ = lab
    t0 = time.monotonic()
    browser.get(url)
    assert browser.execute_async_script(_RUN, None) == "ran"
    frame = _until(lambda: browser.find_elements(By.CSS_SELECTOR, ".jp-OutputArea-output iframe"),
                   t0 + 120, "no iframe in the cell's output: the interactive view did not appear")[0]
    assert "index.html?ui=" in frame.get_attribute("src")  # trame's page, served by the kernel
    browser.execute_script("arguments[0].scrollIntoView()", frame)
    browser.switch_to.frame(frame)

    def view():
        els = [e for e in browser.find_elements(By.CSS_SELECTOR, "canvas, img")
               if e.is_displayed() and e.location["x"] >= 0 and e.size["width"] > 100]
        return max(els, key=lambda e: e.size["width"] * e.size["height"]) if els else None

    canvas = _until(view, t0 + 150, "the trame view never drew the head")

    def shot():
        return np.asarray(Image.open(io.BytesIO(canvas.screenshot_as_png)).convert("RGB"), int)

    before = _until(lambda: (lambda a: a if a.std() > 10 else None)(shot()), t0 + 150,
                    "the trame view stayed blank")
    browser.switch_to.default_content()
    assert abs(float(browser.execute_async_script(_RUN, PROBE))) < 1.0  # t = 0: pitch 0°
    browser.switch_to.frame(frame)
    # drag the slider's handle (at 10 % of the width, 8 % above the bottom: add_slider_widget's
    # pointa/pointb in interactive_plotter) about half way along
    w, h = canvas.size["width"], canvas.size["height"]
    chain = ActionChains(browser).move_to_element_with_offset(canvas, 0.115 * w - w / 2,
                                                              h * (0.5 - 0.08))
    chain = chain.pause(0.3).click_and_hold().pause(0.5)
    for _ in range(10):
        chain = chain.move_by_offset(int(0.04 * w), 0).pause(0.1)
    chain.pause(0.5).release().perform()
    top = slice(0, int(0.8 * before.shape[0]))  # the head, above the slider

    def changed():
        a = shot()
        return a if (np.abs(a[top] - before[top]).max(-1) > 30).mean() > 0.03 else None

    after = _until(changed, time.monotonic() + 20, "moving the slider did not change the view")
    browser.switch_to.default_content()
    pitch = float(browser.execute_async_script(_RUN, PROBE))
    # the slider now stands about half way (t ≈ 0.8–1.3 s): the head is pitched by the motion's
    # own angle there, 25 · sin(π t / 2) ≥ 19°; anywhere past the start it is > 5°
    assert 5.0 < pitch <= 25.01
    motion = 25 * np.sin(np.pi * (np.arange(60) / 30) / 2)
    assert np.abs(motion - pitch).min() < 1e-3  # exactly one frame's pose of the motion
    assert after.shape == before.shape and time.monotonic() - t0 < 180
