"""Where things live: project root, data (cache) directory and runs directory.

Every path in notebooks and scripts comes from here, never from literals.
Each location can be overridden with an environment variable:

=====================  ===============================  ==========================
variable               default                          what
=====================  ===============================  ==========================
``ANALYSIS_ROOT``      the checkout holding the package  project root
``ANALYSIS_DATA_DIR``  ``<root>/data``                   generated corpora (cache)
``ANALYSIS_RUNS_DIR``  ``<root>/runs``                   run outputs
=====================  ===============================  ==========================
"""

from __future__ import annotations

import os
from pathlib import Path

#: Default seed of the demo corpus and of runs.
DEFAULT_SEED = 0


def project_root() -> Path:
    """Project root: ``$ANALYSIS_ROOT``, else the checkout this package lives in, else the cwd."""
    env = os.environ.get("ANALYSIS_ROOT")
    if env:
        return Path(env).expanduser().resolve()
    here = Path(__file__).resolve()
    # src/analysis/core/config.py -> checkout root (editable install)
    candidate = here.parents[3]
    if (candidate / "pyproject.toml").is_file() and (candidate / "src" / "analysis").is_dir():
        return candidate
    return Path.cwd().resolve()


def data_dir() -> Path:
    """Directory for generated corpora (the demo speaker cache): ``$ANALYSIS_DATA_DIR``."""
    env = os.environ.get("ANALYSIS_DATA_DIR")
    return Path(env).expanduser().resolve() if env else project_root() / "data"


def runs_dir() -> Path:
    """Directory under which every run gets its folder: ``$ANALYSIS_RUNS_DIR``."""
    env = os.environ.get("ANALYSIS_RUNS_DIR")
    return Path(env).expanduser().resolve() if env else project_root() / "runs"


def notebooks_dir() -> Path:
    """The paper's notebooks, ``<root>/notebooks``."""
    return project_root() / "notebooks"


def manifests_dir() -> Path:
    """Corpus manifests shipped with the project, ``<root>/data_manifests``."""
    return project_root() / "data_manifests"


def shared_data_dir() -> Path | None:
    """Real-data fixtures beside the checkout (``../shared/data``), or ``None`` when absent."""
    env = os.environ.get("ANALYSIS_SHARED_DATA")
    path = Path(env) if env else project_root().parent / "shared" / "data"
    return path if path.is_dir() else None
