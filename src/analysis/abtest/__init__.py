"""The subjective A-B test of §5: protocol, sheets, stimuli, the browser page and Table 2.

``protocol`` (segments, per-subject sheets) → ``sheets`` (answer key, printable sheets,
responses) → ``stimuli`` (one video per segment and system) → ``page`` (a self-contained
browser test) → ``analysis`` (Table 2). Sits above :mod:`analysis.evaluation` and
:mod:`analysis.render`; nothing below imports it.
"""
