"""One exception family for the whole package.

Every message names the file or parameter at fault and what to do about it.
Catch :class:`AnalysisError` to handle any of them.
"""

from __future__ import annotations


class AnalysisError(Exception):
    """Base class of every error raised on purpose by :mod:`analysis`."""


class ManifestError(AnalysisError, ValueError):
    """A corpus manifest, or a file it names, is invalid."""


class AudioError(AnalysisError, ValueError):
    """Audio is missing, unreadable, empty or unusable for analysis."""


class PoseError(AnalysisError, ValueError):
    """A head-pose file is missing, malformed or inconsistent."""


class FeatureError(AnalysisError, ValueError):
    """Feature extraction got parameters or data it cannot work with."""


class RenderError(AnalysisError, ValueError):
    """Rendering or video writing got bad angles, a bad camera, audio or output path."""


class ModelError(AnalysisError, ValueError):
    """An HMM got bad data or parameters, or a saved model is invalid."""


class RunError(AnalysisError, RuntimeError):
    """A run directory cannot be created, or a pipeline step failed."""


class ParameterError(AnalysisError, ValueError):
    """An unknown or ill-typed parameter was given (e.g. ``--set key=value``)."""


class ABTestError(AnalysisError, ValueError):
    """A subjective A-B test input is inconsistent: segment list, answer key or responses."""


class AnalysisWarning(UserWarning):
    """Something looks off but analysis can continue (e.g. clipped audio)."""
