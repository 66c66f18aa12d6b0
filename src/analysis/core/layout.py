"""The files of a run directory, named in one place.

A run directory ``runs/<name>/`` is written by the notebook chain (00 → 05b, then 06 and 01b)
and read by the next notebook, by the A-B test builder, by the sweep, by the tests and by
bench/. Each of them asks a :class:`RunLayout` where a file lives instead of joining the path by
hand, so that the run's shape is written down once::

    <run>/
      params.yaml, environment.json, outputs.json      the run's parameters and provenance
      complete.json                                     written last, once the whole chain ran
      notebooks/<notebook>.ipynb                        the executed notebooks
      corpus_summary.json                               00
      features/prosody_<id>.npz, prosody_summary.json   01 (§2.2: P, ΔP, I at 100 Hz)
      tracking/<id>.npz, tracking_summary.json          01b
      labels/<id>.npz, models/lambda_g|lambda_p,
        stage1_summary.json                             02 (Stage I, Λ_g and Λ_p)
      models/bundle.json (+ the saved models),
        stage2_summary.json                             03 (Stage II, Γ_gp and the IOHMM)
      synthesis/<id>.csv|.bvh, videos/<id>.mp4,
        synthesis_summary.json                          04
      metrics.json, table1.md                           05 (Table 1)
      models/step3/, beyond.json, table1_beyond.md      05b
      abtest/, abtest_simulated.json,
        table2_simulated.md                             06 (§5, Table 2)
      figures/<name>.png                                every notebook

A sweep folder (:class:`SweepLayout`) holds one run directory per cell and the sweep's own
summaries. Both classes only *name* paths: nothing is created or read here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["RunLayout", "SweepLayout", "ABTestLayout"]


@dataclass(frozen=True)
class RunLayout:
    """Where every file of one run directory lives.

    Parameters
    ----------
    root : Path
        The run directory. ``RunLayout(Path())`` names the files relative to a run, as
        ``outputs.json`` and :func:`analysis.workflow.runs.require` write them.

    Examples
    --------
    >>> files = RunLayout(Path("runs/demo"))
    >>> files.prosody("story1").as_posix()
    'runs/demo/features/prosody_story1.npz'
    >>> files.relative(files.labels("story1"))
    'labels/story1.npz'
    """

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    # ----------------------------------------------------------------- folders
    @property
    def features_dir(self) -> Path:
        """``features/``: the prosody features of every recording (notebook 01)."""
        return self.root / "features"

    @property
    def labels_dir(self) -> Path:
        """``labels/``: Stage-I gesture and prosody labels per recording (notebook 02)."""
        return self.root / "labels"

    @property
    def models_dir(self) -> Path:
        """``models/``: Λ_g, Λ_p (02), the bundle with Γ_gp and the IOHMM (03)."""
        return self.root / "models"

    @property
    def step3_dir(self) -> Path:
        """``models/step3/``: the step-iii variants (notebook 05b)."""
        return self.models_dir / "step3"

    @property
    def neural_base(self) -> Path:
        """``models/neural`` (``.npz`` + ``.json``): issue 24's neural baseline (notebook 05b;
        :meth:`ModelBundle.load` reads it when present)."""
        return self.models_dir / "neural"

    @property
    def synthesis_dir(self) -> Path:
        """``synthesis/``: the synthesised motion of every target recording (notebook 04)."""
        return self.root / "synthesis"

    @property
    def videos_dir(self) -> Path:
        """``videos/``: original beside synthesised head, with the speech (notebook 04)."""
        return self.root / "videos"

    @property
    def tracking_dir(self) -> Path:
        """``tracking/``: stereo-tracked head angles (notebook 01b)."""
        return self.root / "tracking"

    @property
    def figures_dir(self) -> Path:
        """``figures/``: every notebook's figures."""
        return self.root / "figures"

    @property
    def notebooks_dir(self) -> Path:
        """``notebooks/``: the executed notebooks of ``analysis run``."""
        return self.root / "notebooks"

    @property
    def abtest_dir(self) -> Path:
        """``abtest/``: the default A-B test folder (:class:`ABTestLayout`)."""
        return self.root / "abtest"

    # ----------------------------------------------------------------- the run's records
    @property
    def params(self) -> Path:
        """``params.yaml``: the parameters the run was made with."""
        return self.root / "params.yaml"

    @property
    def environment(self) -> Path:
        """``environment.json``: package versions, platform, git commit, seed."""
        return self.root / "environment.json"

    @property
    def outputs(self) -> Path:
        """``outputs.json``: the run's recorded outputs, relative paths."""
        return self.root / "outputs.json"

    @property
    def complete(self) -> Path:
        """``complete.json``: the completion record, written last by ``analysis run`` once every
        notebook of its chain has run (:func:`analysis.workflow.runs.mark_complete`); a run
        without it is unfinished, whatever else it holds."""
        return self.root / "complete.json"

    @property
    def sweep_cell(self) -> Path:
        """``sweep_cell.json``: status of a run that is a sweep's cell."""
        return self.root / "sweep_cell.json"

    # ----------------------------------------------------------------- summaries, by notebook
    @property
    def corpus_summary(self) -> Path:
        """``corpus_summary.json`` (00)."""
        return self.root / "corpus_summary.json"

    @property
    def prosody_summary(self) -> Path:
        """``prosody_summary.json`` (01): the requested extraction parameters and per-recording
        summaries."""
        return self.root / "prosody_summary.json"

    @property
    def tracking_summary(self) -> Path:
        """``tracking_summary.json`` (01b)."""
        return self.root / "tracking_summary.json"

    @property
    def stage1_summary(self) -> Path:
        """``stage1_summary.json`` (02)."""
        return self.root / "stage1_summary.json"

    @property
    def stage2_summary(self) -> Path:
        """``stage2_summary.json`` (03), with the coupling diagnostic."""
        return self.root / "stage2_summary.json"

    @property
    def synthesis_summary(self) -> Path:
        """``synthesis_summary.json`` (04)."""
        return self.root / "synthesis_summary.json"

    @property
    def metrics(self) -> Path:
        """``metrics.json`` (05, extended by 05b): the run's results."""
        return self.root / "metrics.json"

    @property
    def table1(self) -> Path:
        """``table1.md`` (05)."""
        return self.root / "table1.md"

    @property
    def beyond(self) -> Path:
        """``beyond.json`` (05b)."""
        return self.root / "beyond.json"

    @property
    def table1_beyond(self) -> Path:
        """``table1_beyond.md`` (05b)."""
        return self.root / "table1_beyond.md"

    @property
    def abtest_simulated(self) -> Path:
        """``abtest_simulated.json`` (06): Table 2 of a simulated panel."""
        return self.root / "abtest_simulated.json"

    @property
    def table2_simulated(self) -> Path:
        """``table2_simulated.md`` (06)."""
        return self.root / "table2_simulated.md"

    # ----------------------------------------------------------------- per recording / name
    def prosody(self, recording: str) -> Path:
        """``features/prosody_<recording>.npz`` (:class:`~analysis.features.prosody.ProsodyFeatures`)."""
        return self.features_dir / f"prosody_{recording}.npz"

    def labels(self, recording: str) -> Path:
        """``labels/<recording>.npz``: arrays ``gesture`` and ``prosody`` at the gesture rate."""
        return self.labels_dir / f"{recording}.npz"

    def model(self, name: str) -> Path:
        """``models/<name>``: a model saved as ``<name>.npz`` + ``<name>.json`` (``lambda_g``)."""
        return self.models_dir / name

    @property
    def bundle(self) -> Path:
        """``models/bundle.json``: written last by :meth:`ModelBundle.save`, so it marks a
        complete bundle."""
        return self.models_dir / "bundle.json"

    def synthesis_csv(self, recording: str) -> Path:
        """``synthesis/<recording>.csv``: synthesised Euler angles (notebook 04)."""
        return self.synthesis_dir / f"{recording}.csv"

    def synthesis_bvh(self, recording: str) -> Path:
        """``synthesis/<recording>.bvh``."""
        return self.synthesis_dir / f"{recording}.bvh"

    def video(self, recording: str) -> Path:
        """``videos/<recording>.mp4``."""
        return self.videos_dir / f"{recording}.mp4"

    def tracking(self, recording: str) -> Path:
        """``tracking/<recording>.npz`` (notebook 01b)."""
        return self.tracking_dir / f"{recording}.npz"

    def figure(self, name: str) -> Path:
        """``figures/<name>`` (``name`` with its suffix, e.g. ``stage1_topology.png``)."""
        return self.figures_dir / name

    def notebook(self, name: str) -> Path:
        """``notebooks/<name>.ipynb`` (``.ipynb`` added when missing)."""
        return self.notebooks_dir / (name if name.endswith(".ipynb") else f"{name}.ipynb")

    def relative(self, path: str | Path) -> str:
        """``path`` relative to the run, with ``/`` separators (as ``outputs.json`` lists it).

        A relative ``path`` is taken as relative to the run already.
        """
        p = Path(path)
        if p.is_absolute() or (self.root.parts and p.parts[:len(self.root.parts)]
                               == self.root.parts):
            p = p.relative_to(self.root)
        return p.as_posix()


@dataclass(frozen=True)
class SweepLayout:
    """Where the files of a sweep folder live: one run directory per cell and the summaries.

    Examples
    --------
    >>> SweepLayout(Path("runs/lc")).cell("seed-0").metrics.as_posix()
    'runs/lc/seed-0/metrics.json'
    """

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    def cell(self, cell_id: str) -> RunLayout:
        """The run directory of one cell, ``<sweep>/<cell id>/``."""
        return RunLayout(self.root / cell_id)

    @property
    def status(self) -> Path:
        """``sweep.json``: the plan and every cell's status."""
        return self.root / "sweep.json"

    @property
    def table(self) -> Path:
        """``sweep.csv``: one row per cell."""
        return self.root / "sweep.csv"

    @property
    def report(self) -> Path:
        """``sweep.md``: mean ± sd over seeds per grid point."""
        return self.root / "sweep.md"

    @property
    def figures_dir(self) -> Path:
        """``figures/``."""
        return self.root / "figures"

    def figure(self, name: str) -> Path:
        """``figures/<name>``."""
        return self.figures_dir / name

    @property
    def learning_curve(self) -> Path:
        """``learning_curve.json`` (notebook 07)."""
        return self.root / "learning_curve.json"


@dataclass(frozen=True)
class ABTestLayout:
    """Where the files of an A-B test folder live (:func:`analysis.abtest.build.build_abtest`).

    Two bundles that never mix: ``page/`` is what a subject is sent or served — ``index.html``
    and ``stimuli/`` with neutral names, nothing that names a system or a segment — and ``key/``
    is the experimenter's (answer key, stimuli key, segments, build record). The printable
    ``sheets/`` (pair numbers only) sit beside them.
    """

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    @property
    def page_dir(self) -> Path:
        """``page/``: the subject's bundle (send or serve this folder alone)."""
        return self.root / "page"

    @property
    def page(self) -> Path:
        """``page/index.html``: the test page."""
        return self.page_dir / "index.html"

    @property
    def stimuli_dir(self) -> Path:
        """``page/stimuli/``: one video per (segment, system), neutral names."""
        return self.page_dir / "stimuli"

    @property
    def key_dir(self) -> Path:
        """``key/``: the experimenter's files; keep them away from the subjects."""
        return self.root / "key"

    @property
    def sheets_dir(self) -> Path:
        """``sheets/``: printable answer sheets."""
        return self.root / "sheets"

    def sheet_html(self, subject: str) -> Path:
        """``sheets/<subject>.html``."""
        return self.sheets_dir / f"{subject}.html"

    def sheet_csv(self, subject: str) -> Path:
        """``sheets/<subject>.csv``: a paper sheet is typed into it."""
        return self.sheets_dir / f"{subject}.csv"

    @property
    def segments(self) -> Path:
        """``key/segments.csv``."""
        return self.key_dir / "segments.csv"

    @property
    def answer_key(self) -> Path:
        """``key/answer_key.csv``: which system is A and B in every pair."""
        return self.key_dir / "answer_key.csv"

    @property
    def stimuli_key(self) -> Path:
        """``key/stimuli_key.csv``: which (segment, system) every stimulus shows."""
        return self.key_dir / "stimuli_key.csv"

    @property
    def build(self) -> Path:
        """``key/build.json``: parameters, counts and environment of the build."""
        return self.key_dir / "build.json"
