"""jsonschema without its IRI parser in the processes that run notebooks
(:mod:`analysis.workflow._lean_imports`): the parser is not built, nbformat still validates,
jsonschema's other format checks still work, and ``rfc3987_syntax`` stays importable."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PROBE = r"""
import importlib.util, json, sys
import analysis.workflow.pipeline  # imports papermill and nbformat
out = {"parser_built": "rfc3987_syntax" in sys.modules, "jsonschema": "jsonschema" in sys.modules}
import jsonschema, nbformat
checker = jsonschema.FormatChecker()
out["date_ok"] = checker.conforms("2026-12-23", "date")
out["date_bad"] = checker.conforms("2026-13-45", "date")
nb = nbformat.read(sys.argv[1], as_version=4)
nbformat.validate(nb)
broken = json.loads(open(sys.argv[1]).read())
del broken["cells"][0]["source"]
try:
    nbformat.validate(nbformat.from_dict(broken))
    out["broken_refused"] = False
except nbformat.ValidationError:
    out["broken_refused"] = True
if importlib.util.find_spec("rfc3987_syntax") is not None:
    import rfc3987_syntax
    out["later_import"] = rfc3987_syntax.is_valid_syntax("iri", "http://example.org/ä")
print(json.dumps(out))
"""


def test_notebook_processes_skip_the_iri_parser_and_still_validate():
    r = subprocess.run([sys.executable, "-c", PROBE, str(ROOT / "notebooks" / "02_stage1_patterns.ipynb")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    fast = importlib.util.find_spec("rfc3987") is not None  # jsonschema's own fast checker
    assert out["jsonschema"] and (fast or not out["parser_built"])
    assert out["date_ok"] is True and out["date_bad"] is False  # the other checks are intact
    assert out["broken_refused"] is True  # nbformat still validates, and refuses a broken one
    if importlib.util.find_spec("rfc3987_syntax") is not None:
        assert out["later_import"] is True  # still importable, and it works, for anyone else
