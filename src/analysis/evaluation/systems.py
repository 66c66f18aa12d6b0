"""TEMPORARY re-exports while issue 19's import mapping is applied outside evaluation/; to be
deleted. The code lives in :mod:`analysis.evaluation.registry` (the systems),
:mod:`analysis.evaluation.table1` (the evaluation) and :mod:`analysis.evaluation.report` (the
text)."""

from analysis.evaluation.registry import (REGISTRY, SYSTEMS, System, SystemInput,  # noqa: F401
                                          label_system, register_system, system_names)
from analysis.evaluation.report import PAPER_TABLE1, format_table1, verdicts  # noqa: F401
from analysis.evaluation.table1 import (DIFFERENCE_METRICS, METRICS, CollectedRecording,  # noqa: F401
                                        Fold, HeldOutRecording, collect_system_draws,
                                        differences, draw_rng, evaluate_folds, evaluate_systems,
                                        fit_fixed_cca_weights, redraw_gap_fill)
