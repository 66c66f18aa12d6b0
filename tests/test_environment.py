"""environment.yml (conda route) and pyproject.toml (pip route) name the same dependencies."""

from __future__ import annotations

import re
import sys

import pytest
import yaml

from analysis.core import config

ROOT = config.project_root()

#: conda-forge name -> pip (PyPI) name, where they differ.
CONDA_TO_PIP = {
    "pytorch": "torch",
    "pytorch-cpu": "torch",
}
#: Named in environment.yml but not in pyproject.toml, each with its reason.
ENV_ONLY = {
    "python": "the interpreter",
    "pip": "installs the pip: block",
    "torch": "pomegranate's dependency; the CPU build is chosen explicitly "
             "(constraints.txt pins it for pip)",
}
#: Packages conda-forge lacks (under this name): the only ones allowed in the pip: block.
PIP_ONLY = {"opencv-contrib-python-headless"}

_REQ = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(\[[^\]]*\])?\s*(.*?)\s*(#.*)?$")


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def split_req(req: str) -> tuple[str, str]:
    """'numpy >=1.24' or 'numpy>=1.24' -> ('numpy', '>=1.24'); conda 'python=3.11' too."""
    m = _REQ.match(req)
    assert m, f"cannot parse requirement {req!r}"
    spec = m.group(3).replace(" ", "")
    if re.match(r"^=[^=]", spec):  # conda's 'name=1.2' means '==1.2.*'
        spec = "=" + spec
    return _norm(m.group(1)), spec


def pyproject_requirements_regex(text: str) -> dict[str, list[str]]:
    """Tiny fallback parser for Python 3.10 (no tomllib, tomli not installed):
    the quoted strings of ``dependencies = [...]`` and of each optional-dependency list."""
    out = {}
    for m in re.finditer(r"(?m)^([A-Za-z0-9_-]+)\s*=\s*\[(.*?)\]", text, re.S):
        key, body = m.group(1), m.group(2)
        body = re.sub(r"(?m)#.*$", "", body)
        items = re.findall(r'"([^"]*)"', body)
        if key == "dependencies" or key in {"test"}:
            out[key] = items
    return out


def pyproject_requirements() -> dict[str, list[str]]:
    text = (ROOT / "pyproject.toml").read_text()
    if sys.version_info >= (3, 11):
        import tomllib

        data = tomllib.loads(text)
        return {"dependencies": data["project"]["dependencies"],
                **data["project"].get("optional-dependencies", {})}
    return pyproject_requirements_regex(text)


def environment() -> dict:
    return yaml.safe_load((ROOT / "environment.yml").read_text())


def environment_requirements() -> tuple[dict[str, str], dict[str, str], list[str]]:
    """(conda deps mapped to pip names -> spec, pip-block deps -> spec, raw pip block)."""
    conda, pip_block = {}, []
    for dep in environment()["dependencies"]:
        if isinstance(dep, dict):
            assert list(dep) == ["pip"], dep
            pip_block = dep["pip"]
            continue
        name, spec = split_req(dep)
        name = CONDA_TO_PIP.get(name, name)
        assert name not in conda, f"{name} twice in environment.yml"
        conda[name] = spec
    pip = dict(split_req(r) for r in pip_block if not r.startswith("-e"))
    return conda, pip, pip_block


def test_regex_fallback_agrees_with_tomllib():
    if sys.version_info < (3, 11):
        pytest.skip("tomllib needs Python 3.11 (skip allowed in CI)")
    text = (ROOT / "pyproject.toml").read_text()
    full = pyproject_requirements()
    assert pyproject_requirements_regex(text) == {k: full[k] for k in ("dependencies", "test")}


def test_same_dependencies_and_bounds():
    reqs = pyproject_requirements()
    wanted = dict(split_req(r) for r in reqs["dependencies"] + reqs["test"])
    conda, pip, _ = environment_requirements()
    named = {**{k: v for k, v in conda.items() if k not in ENV_ONLY}, **pip}
    assert set(named) == set(wanted), (
        f"only in environment.yml: {sorted(set(named) - set(wanted))}; "
        f"only in pyproject.toml: {sorted(set(wanted) - set(named))}")
    for name, spec in wanted.items():
        assert named[name] == spec, f"{name}: pyproject {spec!r} vs environment.yml {named[name]!r}"
    assert not set(conda) & set(pip), "a package is in both the conda list and the pip: block"


def test_environment_only_entries_are_justified():
    conda, _, _ = environment_requirements()
    extra = {k for k in conda if k not in {_norm(split_req(r)[0]) for r in
                                           sum(pyproject_requirements().values(), [])}}
    assert extra == set(ENV_ONLY)
    constraints = (ROOT / "constraints.txt").read_text()
    assert re.search(r"(?m)^torch==", constraints), "torch is pinned for pip in constraints.txt"


def test_pip_block_only_for_what_conda_forge_lacks():
    _, pip, pip_block = environment_requirements()
    assert set(pip) <= PIP_ONLY
    assert pip_block[-1] == "-e ."


def test_environment_header():
    env = environment()
    assert env["name"] == "prosody-head-gesture"
    assert env["channels"][0] == "conda-forge"
    assert "defaults" not in env["channels"]
    conda, _, _ = environment_requirements()
    assert conda["python"] == "==3.11"
    text = (ROOT / "pyproject.toml").read_text()
    assert re.search(r'requires-python\s*=\s*">=3.10,<3.13"', text)


@pytest.mark.parametrize("req, expected", [
    ("numpy >=1.24", ("numpy", ">=1.24")),
    ("pomegranate>=1.0,<2", ("pomegranate", ">=1.0,<2")),
    ("python=3.11", ("python", "==3.11")),
    ("Praat_Parselmouth >= 0.4.3  # comment", ("praat-parselmouth", ">=0.4.3")),
    ("pip", ("pip", "")),
])
def test_split_req(req, expected):
    assert split_req(req) == expected
