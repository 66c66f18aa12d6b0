"""Shared fixtures: a fixed-seed rng, the shared real-data folder, a scratch runs dir."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.core import config


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def shared_data():
    """``../shared/data`` or skip."""
    path = config.shared_data_dir()
    if path is None:
        pytest.skip("../shared/data is absent")
    return path


@pytest.fixture
def tmp_runs(tmp_path, monkeypatch):
    """Point runs and data dirs at a temporary folder."""
    monkeypatch.setenv("ANALYSIS_RUNS_DIR", str(tmp_path / "runs"))
    monkeypatch.setenv("ANALYSIS_DATA_DIR", str(tmp_path / "data"))
    return tmp_path
