"""Import jsonschema (under nbformat and papermill) without its IRI parser: ~1.7 s less per process.

Every process that runs or reads notebooks imports nbformat, and nbformat imports jsonschema.
With the ``format-nongpl`` extra that jupyterlab's dependencies install, jsonschema's
``_format`` module imports ``rfc3987_syntax``, which builds Lark Earley parsers for the IRI
grammar at import time: 1.5–1.8 s of CPU in every such process (measured on the shared 2-core
box; python-jsonschema/jsonschema#1428, opendatahub-io/notebooks#3532). The only use of that
parser is jsonschema's ``iri`` / ``iri-reference`` format check, which no notebook schema asks
for: nbformat validates notebooks without it, with the same result.

Importing this module (first, before nbformat or papermill) calls :func:`import_jsonschema`,
which imports jsonschema once with ``rfc3987_syntax`` unimportable (a
``None`` entry in :data:`sys.modules`, which jsonschema's ``suppress(ImportError)`` expects when
the optional package is absent) and removes the entry at once, so a later
``import rfc3987_syntax`` by anyone works as usual. What changes, in the processes that import
this package's notebook runner: jsonschema's ``FormatChecker`` does not check the ``iri`` and
``iri-reference`` formats (it accepts any string there, as it does wherever ``rfc3987_syntax``
is not installed). Where jsonschema is already imported, or ``rfc3987`` (the GPL checker, which
jsonschema prefers and which is fast) is installed, nothing is done.
"""

from __future__ import annotations

import importlib.util
import sys

_BLOCKED = "rfc3987_syntax"


def import_jsonschema() -> None:
    """Import jsonschema without building ``rfc3987_syntax``'s parsers (module docstring)."""
    if "jsonschema" in sys.modules or _BLOCKED in sys.modules:
        return
    try:
        fast = importlib.util.find_spec("rfc3987") is not None
    except (ImportError, ValueError):
        fast = False
    if fast:
        return
    sys.modules[_BLOCKED] = None  # type: ignore[assignment]
    try:
        import jsonschema  # noqa: F401
    except ImportError:  # not installed: nbformat's own import says so, by name
        pass
    finally:
        if sys.modules.get(_BLOCKED, 0) is None:
            del sys.modules[_BLOCKED]


import_jsonschema()
