"""The suite's own rules (issue 20 items 4 and 5): under CI=true a skip is a failure; markers are
strict, an xfail that passes fails, and every test has a timeout."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

CONFTEST = Path(__file__).with_name("conftest.py")

INNER = '''
import pytest

def test_needs_a_tool():
    pytest.skip("sometool is not installed")

def test_allowed():
    pytest.skip("only on Python 2 (skip allowed in CI)")

@pytest.mark.xfail(reason="recorded failure")
def test_recorded_failure():
    assert False
'''


@pytest.mark.parametrize("ci, failed, skipped", [("true", 1, 1), ("", 0, 2)])
def test_a_skip_fails_under_ci(pytester, monkeypatch, ci, failed, skipped):
    shutil.copy(CONFTEST, pytester.path / "conftest.py")
    shutil.copy(CONFTEST.with_name("_jit_warmup.py"), pytester.path)  # the conftest imports it
    pytester.makepyfile(test_inner=INNER)
    monkeypatch.setenv("CI", ci)
    res = pytester.runpytest_subprocess("-p", "no:cacheprovider")
    res.assert_outcomes(failed=failed, skipped=skipped, xfailed=1)
    if ci:
        res.stdout.fnmatch_lines(["*CI=true and test_inner.py::test_needs_a_tool skipped: "
                                  "*sometool is not installed*"])


def test_pytest_is_strict(pytestconfig):
    assert "--strict-markers" in pytestconfig.getini("addopts")
    assert pytestconfig.getini("xfail_strict") is True
    assert float(pytestconfig.getini("timeout")) > 0
    assert pytestconfig.pluginmanager.hasplugin("timeout")
