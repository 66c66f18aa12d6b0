"""What made a result: package versions, Python, platform, git commit and seed.

Every run records it in ``environment.json`` (:func:`analysis.workflow.runs.new_run`) and every
A-B test folder in its ``build.json`` (:func:`analysis.abtest.build.build_abtest`); it sits on
the lowest floor so that both can use it.
"""

from __future__ import annotations

import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

from analysis.core import config

__all__ = ["TRACKED_PACKAGES", "environment_info", "git_commit"]

#: Packages whose versions every run records.
TRACKED_PACKAGES = (
    "numpy", "scipy", "numba", "pomegranate", "torch", "praat-parselmouth",
    "opencv-contrib-python-headless", "matplotlib", "pyvista", "papermill", "pyyaml",
)


def git_commit(root: Path) -> str | None:
    """``git rev-parse HEAD`` in ``root``, or ``None`` outside a checkout (or without git)."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                             text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def environment_info(seed: int | None = None) -> dict:
    """Package versions (:data:`TRACKED_PACKAGES`, ``None`` when absent), Python, platform,
    git commit of the project root and ``seed``."""
    versions = {}
    for pkg in TRACKED_PACKAGES:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "machine": platform.machine(),
        "packages": versions,
        "git_commit": git_commit(config.project_root()),
        "seed": seed,
    }
