"""The ground floor: what every other floor uses and nothing of the paper's method.

:mod:`~analysis.core.errors` (the one exception family), :mod:`~analysis.core.config` (project
paths, overridable by environment variables), :mod:`~analysis.core.rotations` (the one Euler /
matrix / axis-angle module), :mod:`~analysis.core.labels` (frame-label segments, entropy and
mutual information), :mod:`~analysis.core.rng` (seeded generators), :mod:`~analysis.core.threads`
(BLAS thread control), :mod:`~analysis.core.jsonable`, :mod:`~analysis.core.layout` (the files
of a run directory) and :mod:`~analysis.core.provenance` (what a run records of its machine).
"""
