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
