"""Figures for the notebooks. Every function returns a :class:`matplotlib.figure.Figure`.

Figures are built with the object-oriented API (``matplotlib.figure.Figure``, no
``pyplot``), so they work headless (Agg) and never pile up in pyplot"s global state; in a
notebook the returned figure displays itself, and ``fig.savefig(path)`` writes it; the notebooks
save with :func:`save_figure` and display ``shown(fig)``, the saved PNG (drawn once, not twice).

One module per notebook topic: :mod:`.corpus` (00), :mod:`.prosody` (01), :mod:`.tracking` (01b),
:mod:`.models` (Stage I / II, 02–03), :mod:`.evaluation` (synthesis and Table 1, 04–05),
:mod:`.abtest` (06), :mod:`.sweeps` (07); :mod:`.common` holds the label colours and shading and
:func:`save_figure`. Every public name is re-exported here (``plots.branch_means(...)``).
"""


from analysis.plots.common import (ANGLE_NAMES, LABEL_COLORS, METRIC_LABELS, SYSTEM_NAMES,
                                   label_colour, label_runs, metric_label, save_figure,
                                   shade_labels, shown, system_name)
from analysis.plots.corpus import plot_pose_angles, plot_waveform
from analysis.plots.prosody import (plot_pitch_activity, plot_prosody_features,
                                    plot_waveform_envelope, prosody_figure)
from analysis.plots.tracking import tracking_diagnostics, tracking_error, tracking_reference
from analysis.plots.models import (GESTURE_WORDS, branch_means, gesture_branch_names, joint_patterns, log_likelihood_curves,
                                   parallel_hmm_topology, restart_log_likelihoods, segmentation)
from analysis.plots.evaluation import (coupling_nulls, motion_comparison, paired_differences,
                                       system_comparison, variations)
from analysis.plots.abtest import abtest_scores
from analysis.plots.sweeps import sweep_curves

__all__ = ["ANGLE_NAMES", "GESTURE_WORDS", "LABEL_COLORS", "METRIC_LABELS", "SYSTEM_NAMES",
           "abtest_scores", "branch_means", "coupling_nulls", "gesture_branch_names",
           "metric_label", "system_name",
           "joint_patterns", "label_colour", "label_runs", "log_likelihood_curves",
           "motion_comparison", "paired_differences", "parallel_hmm_topology",
           "plot_pitch_activity", "plot_pose_angles", "plot_prosody_features", "plot_waveform",
           "plot_waveform_envelope", "prosody_figure", "restart_log_likelihoods", "save_figure",
           "segmentation", "shade_labels", "shown", "sweep_curves", "system_comparison",
           "tracking_diagnostics", "tracking_error", "tracking_reference", "variations"]
