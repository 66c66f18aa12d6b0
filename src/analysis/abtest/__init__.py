"""The subjective A-B test of §5: protocol, sheets, stimuli, the browser page and Table 2.

* :mod:`~analysis.abtest.protocol` — segments cut at pauses (or a hand-made list) and the
  seeded 30-pair sheet of every subject;
* :mod:`~analysis.abtest.sheets` — ``answer_key.csv``, printable sheets, responses;
* :mod:`~analysis.abtest.stimuli` — one video per (segment, system) with the speech
  (:func:`analysis.render.to_video`);
* :mod:`~analysis.abtest.page` — a self-contained ``index.html`` that runs the test;
* :mod:`~analysis.abtest.build` — all of it from a finished run (``python -m analysis abtest build``);
* :mod:`~analysis.abtest.table2` — Table 2 (``python -m analysis abtest analyse``);
* :mod:`~analysis.abtest.simulate` — a synthetic listener panel, only to exercise the analysis.

Sits above :mod:`analysis.evaluation` and :mod:`analysis.render`; nothing below imports it.
"""
