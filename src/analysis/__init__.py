"""Prosody-driven head-gesture animation (Sargin et al., ICASSP 2007).

Data flows one way through the subpackages, floor by floor from the bottom up::

    core → corpus → features → hmm → models → synthesis → evaluation → abtest
                                                 render, plots beside;  demo, workflow on top

``core``        errors, paths (config), rotations, frame labels and their information, rng,
                threads, the files of a run directory (layout), provenance
``corpus``      YAML manifests, audio and pose-file readers, one module per pose format, BVH
``features``    f^p prosody (§2.2), f^g gesture features and the stereo tracker (§2.1), windows
``hmm``         the parallel HMM of §3.1 (EM, starts, merge–split moves, restarts), emissions,
                the IOHMM baseline, backends
``models``      Stage I (Λ_g, Λ_p), Stage II (Γ_gp, IOHMM), the step-iii variants, the bundle
``synthesis``   §4 steps i–v
``evaluation``  §5 metrics, the systems and their controls, Table 1, coupling, statistics
``render``      the 3-D head, previews and mp4;  ``plots``: the notebooks' figures
``abtest``      the subjective A-B test of §5 (stimuli, sheets, page, Table 2)
``demo``        the demo speaker with planted patterns, built from the floors below
``workflow``    the notebook pipeline, sweeps, runs, teaching

A module imports only from its own floor or the floors below; the contracts are in
``pyproject.toml`` (``[tool.importlinter]``) and ``docs/ARCHITECTURE.md`` draws the map.
"""

__version__ = "0.1.0"
