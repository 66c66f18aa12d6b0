"""A newcomer's path (issue 22): the project installs without warnings of its own, ``make lab``
starts as root, and every subcommand's ``--help`` shows its defaults."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _toml(path: Path) -> dict:
    try:
        import tomllib
    except ModuleNotFoundError:  # pragma: no cover - py3.10
        import tomli as tomllib
    return tomllib.loads(path.read_text(encoding="utf-8"))


def test_license_is_an_spdx_string_and_setuptools_does_not_warn(tmp_path):
    """setuptools ≥ 77 deprecates ``license = {text = ...}`` (builds fail after 2027-02-18)."""
    project = _toml(ROOT / "pyproject.toml")
    assert project["project"]["license"] == "MIT"
    req = [r for r in project["build-system"]["requires"] if r.startswith("setuptools")]
    assert req and int(re.search(r">=\s*(\d+)", req[0]).group(1)) >= 77
    # the metadata step is where setuptools reads project.license: it must print no deprecation
    code = ("import os, sys; from setuptools import build_meta as b; os.chdir(sys.argv[1]); "
            "b.prepare_metadata_for_build_wheel(sys.argv[2])")
    r = subprocess.run([sys.executable, "-c", code, str(ROOT), str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "deprecat" not in (r.stdout + r.stderr).lower(), (r.stdout + r.stderr)[-3000:]
    meta = next(tmp_path.glob("*.dist-info/METADATA")).read_text()
    assert "License-Expression: MIT" in meta


def _make_lab_command(tmp_path: Path) -> list[str]:
    """The jupyter command line ``make lab`` runs (``make -n`` with a bootstrapped stand-in venv)."""
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    (venv / ".bootstrapped").touch()
    r = subprocess.run(["make", "-s", "-n", "lab", f"VENV={venv}"], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    line = next(ln for ln in r.stdout.splitlines() if "jupyter lab" in ln)
    import shlex
    cmd = shlex.split(line)
    assert cmd[0] == str(venv / "bin" / "jupyter")
    return cmd


def test_make_lab_allows_root_and_serves_the_runs(tmp_path):
    """As root JupyterLab refuses to start without --allow-root; its root must be the checkout
    (runs/<run>/notebooks/ reachable), opening on notebooks/. The command is started for real."""
    pytest.importorskip("jupyterlab")
    if not Path("/usr/bin/make").exists() and not any(
            (Path(d) / "make").exists() for d in os.environ.get("PATH", "").split(os.pathsep)):
        pytest.skip("make is not installed")
    cmd = _make_lab_command(tmp_path)
    assert ("--allow-root" in cmd) == (os.geteuid() == 0)
    assert f"--ServerApp.root_dir={ROOT}" in cmd
    assert "--LabApp.default_url=/lab/tree/notebooks" in cmd
    jupyter = Path(sys.executable).with_name("jupyter")
    if not jupyter.exists():
        pytest.skip("no jupyter beside this interpreter")
    import socket
    import time
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = tmp_path / "lab.log"
    env = {**os.environ, "JUPYTER_RUNTIME_DIR": str(tmp_path / "rt"),
           "JUPYTER_CONFIG_DIR": str(tmp_path / "cfg")}
    with log.open("w") as fh:
        proc = subprocess.Popen([str(jupyter), *cmd[1:], "--no-browser", f"--ServerApp.port={port}",
                                 "--ServerApp.ip=127.0.0.1", "--IdentityProvider.token=t22"],
                                stdout=fh, stderr=subprocess.STDOUT, env=env)
    try:
        t0, body = time.monotonic(), None
        while body is None:
            assert proc.poll() is None, log.read_text()[-3000:]
            assert time.monotonic() - t0 < 90, log.read_text()[-3000:]
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/contents?token=t22",
                                            timeout=5) as resp:
                    body = resp.read().decode()
            except OSError:
                time.sleep(0.5)
        import json
        names = {c["name"] for c in json.loads(body)["content"]}
        assert {"notebooks", "src", "Makefile"} <= names  # the checkout, so runs/ when it exists
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:  # pragma: no cover
            proc.kill()


def _subparsers(parser):
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield name, sub
                for inner, subsub in _subparsers(sub):
                    yield f"{name} {inner}", subsub


def test_every_subcommand_help_shows_its_defaults():
    """``--help`` of every subcommand names each option's default (issue 22): the oracle is the
    parser's own ``default`` of every option that has one."""
    import argparse

    from analysis.__main__ import _parser

    subs = dict(_subparsers(_parser()))
    assert {"run", "synthesize", "render", "sweep", "abtest build", "abtest analyse"} <= set(subs)
    for name, sub in subs.items():
        text = " ".join(sub.format_help().split())
        for a in sub._actions:
            if (not a.option_strings or a.default is None or a.default is False
                    or a.default is argparse.SUPPRESS or a.default == []):
                continue
            shown = f"default: {a.default}" in text or (
                a.help and "default" in a.help and str(a.default) in text)
            assert shown, f"`{name} --help` does not show {a.option_strings[0]}'s default {a.default!r}"


def test_project_root_is_the_checkout_whatever_the_cwd(tmp_path, monkeypatch):
    """data/ and runs/ belong to the checkout, not to wherever a command is typed (config.py
    moved into core/ in the re-floor and had fallen back to the cwd)."""
    from analysis.core import config

    monkeypatch.delenv("ANALYSIS_ROOT", raising=False)
    monkeypatch.chdir(tmp_path)
    assert config.project_root() == Path(config.__file__).resolve().parents[3]
    assert (config.project_root() / "pyproject.toml").is_file()
