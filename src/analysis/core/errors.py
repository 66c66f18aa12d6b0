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


def show_warnings_plainly() -> None:
    """Print an :class:`AnalysisWarning` as ``warning: <message>`` — no file, line number or
    source line of the package's code, which tell a user nothing; other warnings keep Python's
    format. Installed by the command line (:mod:`analysis.__main__`); idempotent."""
    import warnings

    current = warnings.formatwarning
    if getattr(current, "_analysis_plain", False):
        return

    def formatwarning(message, category, filename, lineno, line=None):
        if isinstance(category, type) and issubclass(category, AnalysisWarning):
            return f"warning: {message}\n"
        return current(message, category, filename, lineno, line)

    formatwarning._analysis_plain = True
    warnings.formatwarning = formatwarning
