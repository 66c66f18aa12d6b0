"""Kernel-start retries of ``execute_notebook`` (issue 14): papermill's execute is replaced by a
scripted stand-in, so the oracle is the exact sequence of calls it saw and the files it wrote."""

from __future__ import annotations

import errno
import json
import os
import platform
import sys

import papermill
import pytest
import zmq
from nbclient.exceptions import DeadKernelError
from papermill.exceptions import PapermillExecutionError

from analysis.workflow import notebook_runner as nr
from analysis.core.errors import ParameterError, RunError

NB = "00_corpus"


def _port_clash():
    """What papermill raises when the kernel lost the port race. Reproduced with jupyter_client
    8.10: a kernel started (``cache_ports=False``) on a shell port another socket holds dies in
    ipykernel's bind with ``ZMQError: Address already in use``, and the parent gets exactly this
    RuntimeError, with no cause attached."""
    return RuntimeError("Kernel died before replying to kernel_info")


def _cell_error():
    return PapermillExecutionError(3, 4, "1/0", "ZeroDivisionError", "division by zero", [])


class Scripted:
    """papermill.execute_notebook stand-in: raises the scripted errors in order, then writes the
    output notebook (``None``: succeed)."""

    def __init__(self, script):
        self.script, self.calls = list(script), []

    def __call__(self, src, out, **kw):
        self.calls.append(out)
        err = self.script.pop(0) if self.script else None
        with open(out, "w") as f:  # papermill writes its copy before any cell runs
            json.dump({"executed": err is None or isinstance(err, PapermillExecutionError)}, f)
        if err is not None:
            raise err
        return {}


@pytest.fixture
def scripted(monkeypatch):
    def install(script):
        fake = Scripted(script)
        monkeypatch.setattr(papermill, "execute_notebook", fake)
        return fake
    return install


def test_a_port_clash_is_retried_once_and_the_notebook_written(scripted, tmp_path):
    fake = scripted([_port_clash(), None])
    out = nr.execute_notebook(NB, tmp_path, {}, retry_wait_s=0.0)
    assert len(fake.calls) == 2 and out == tmp_path / f"{NB}.ipynb"
    assert json.loads(out.read_text()) == {"executed": True}


@pytest.mark.parametrize("first", [
    zmq.error.ZMQError(errno.EADDRINUSE, "Address already in use"),
    OSError(errno.EADDRINUSE, "Address already in use"),
    RuntimeError("Kernel didn't respond in 60 seconds")])
def test_other_kernel_start_failures_are_retried(scripted, tmp_path, first):
    fake = scripted([first, None])
    nr.execute_notebook(NB, tmp_path, {}, retry_wait_s=0.0)
    assert len(fake.calls) == 2


def test_a_cell_error_is_never_retried_and_its_notebook_kept(scripted, tmp_path):
    fake = scripted([_cell_error(), None])
    with pytest.raises(RunError, match=rf"{NB}.ipynb failed in cell 4: ZeroDivisionError") as e:
        nr.execute_notebook(NB, tmp_path, {}, retry_wait_s=0.0)
    assert len(fake.calls) == 1 and e.value.notebook == NB
    assert str(tmp_path / f"{NB}.ipynb") in str(e.value)
    assert json.loads((tmp_path / f"{NB}.ipynb").read_text()) == {"executed": True}


@pytest.mark.parametrize("err", [DeadKernelError("Kernel died"), ValueError("bad"),
                                 zmq.error.ZMQError(errno.EACCES, "Permission denied")])
def test_other_failures_are_not_retried(scripted, tmp_path, err):
    fake = scripted([err, None])
    with pytest.raises(type(err)):
        nr.execute_notebook(NB, tmp_path, {}, retry_wait_s=0.0)
    assert len(fake.calls) == 1


def test_a_persistent_clash_gives_a_clear_run_error_after_n_tries(scripted, tmp_path, monkeypatch):
    waits = []
    monkeypatch.setattr("time.sleep", waits.append)
    fake = scripted([_port_clash() for _ in range(5)])
    with pytest.raises(RunError, match=rf"notebook {NB}.ipynb: its Jupyter kernel failed to start "
                                       r"3 time\(s\).*Kernel died before replying") as e:
        nr.execute_notebook(NB, tmp_path, {}, kernel_attempts=3, retry_wait_s=0.5)
    assert len(fake.calls) == 3 and waits == [0.5, 1.0] and e.value.notebook == NB
    assert "--workers" in str(e.value)


def test_kernel_attempts_is_checked(tmp_path):
    with pytest.raises(ParameterError, match="kernel_attempts=0"):
        nr.execute_notebook(NB, tmp_path, {}, kernel_attempts=0)


def test_is_kernel_start_failure_reads_the_cause_chain():
    assert nr.is_kernel_start_failure(_port_clash())
    wrapped = RuntimeError("setup failed")
    wrapped.__cause__ = zmq.error.ZMQError(errno.EADDRINUSE)
    assert nr.is_kernel_start_failure(wrapped)
    assert not nr.is_kernel_start_failure(_cell_error())
    assert not nr.is_kernel_start_failure(DeadKernelError("Kernel died"))


# ------------------------------------------------------------------ one kernel for a chain
def _notebook(path, *sources):
    import nbformat

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(s) for s in sources]
    nb.cells[0].metadata["tags"] = ["parameters"]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, path)


def _printed(path) -> tuple[list, dict]:
    """The code cells' execution counts, and ``{key: value}`` of every ``KEY value`` line printed
    (stdout only, line by line: a kernel's stderr, a warning on a loaded box, is not mixed in)."""
    import nbformat

    cells = [c for c in nbformat.read(path, 4).cells if c.cell_type == "code"]
    lines = [line for c in cells for o in c.get("outputs", [])
             if o.get("output_type") == "stream" and o.get("name") == "stdout"
             for line in o.get("text", "").splitlines()]
    found = dict(line.split(" ", 1) for line in lines if " " in line)
    return [c.execution_count for c in cells], found


def test_chain_kernel_runs_notebooks_in_one_process_each_on_a_clear_namespace(tmp_path, monkeypatch):
    """The oracle: the kernel's process id (one process for the chain, a new one per notebook
    without it), the names a notebook finds defined, and the execution counts it shows."""
    src = tmp_path / "src"
    src.mkdir()
    _notebook(src / "a.ipynb", "x = 0", "leak = x + 1\nimport json as j",
              "import os\nprint('PID', os.getpid())")
    _notebook(src / "b.ipynb", "y = 0",
              "print('NAMES', sorted(k for k in globals() if not k.startswith('_') and k not in "
              "('In', 'Out', 'get_ipython', 'exit', 'quit')))",
              "print('DUNDERS', sorted(k for k in globals() if k.startswith('__') and "
              "k.endswith('__') and k.strip('_')))",
              "import os, sys\nprint('PID', os.getpid())\nprint('JSON', 'json' in sys.modules)",
              # a spawned worker, as extract_prosody_many starts from 10 min of audio in a kernel:
              # it reads __main__.__spec__, which a bare %reset -f deletes
              "import multiprocessing as mp\nwith mp.get_context('spawn').Pool(1) as pool:\n"
              "    print('SPAWN', pool.apply(abs, (-3,)))")
    monkeypatch.setattr(nr, "notebook_path", lambda name: src / f"{name}.ipynb")
    with nr.ChainKernel() as kernel:
        nr.execute_notebook("a", tmp_path / "chain", {"x": 5}, kernel=kernel)
        nr.execute_notebook("b", tmp_path / "chain", {}, kernel=kernel)
        pid = kernel.pid
    assert kernel.km is None  # shut down at the end of the with block
    counts_a, a = _printed(tmp_path / "chain" / "a.ipynb")
    counts_b, b = _printed(tmp_path / "chain" / "b.ipynb")
    assert int(a["PID"]) == int(b["PID"]) == pid  # the same kernel process
    assert "'y'" in b["NAMES"] and not {"'leak'", "'j'", "'x'"} & set(b["NAMES"][1:-1].split(", "))
    assert b["JSON"] == "True"  # modules stay imported: what the chain saves
    for counts in (counts_a, counts_b):  # each reads as if it had run alone: In [1], [2], ...
        assert counts == list(range(1, len(counts) + 1))
    # without the chain's kernel: a process per notebook
    nr.execute_notebook("a", tmp_path / "alone", {"x": 5})
    nr.execute_notebook("b", tmp_path / "alone", {})
    alone_a, alone_b = (_printed(tmp_path / "alone" / f"{n}.ipynb")[1] for n in "ab")
    assert alone_a["PID"] != alone_b["PID"]
    assert b["NAMES"] == alone_b["NAMES"]  # the names a kernel of its own shows, and no more
    assert b["DUNDERS"] == alone_b["DUNDERS"] and "'__spec__'" in b["DUNDERS"]  # __main__'s own
    assert b["SPAWN"] == alone_b["SPAWN"] == "3"  # a spawned worker starts after the reset


def test_a_notebook_writes_the_same_in_a_chain_kernel_as_alone(tmp_path, demo_run):
    """Notebook 03 on two copies of the shared demo run: in a kernel of its own, and in a chain's
    kernel after notebook 03 already ran there once (its names, figures and imports left
    behind): the same stage2_summary.json and model bundle, byte for byte."""
    import shutil

    from analysis.core.layout import RunLayout

    runs = {k: tmp_path / k for k in ("alone", "chain")}
    for run in runs.values():
        shutil.copytree(demo_run["run"], run)
    params = lambda run: {"run_dir": str(run), "smoke": True}  # noqa: E731
    nr.execute_notebook("03_stage2_joint", tmp_path / "nb_alone", params(runs["alone"]))
    with nr.ChainKernel() as kernel:
        nr.execute_notebook("03_stage2_joint", tmp_path / "nb_first", params(runs["chain"]),
                            kernel=kernel)
        nr.execute_notebook("03_stage2_joint", tmp_path / "nb_chain", params(runs["chain"]),
                            kernel=kernel)
    a, c = RunLayout(runs["alone"]), RunLayout(runs["chain"])
    assert a.stage2_summary.read_bytes() == c.stage2_summary.read_bytes()
    files = sorted(p.relative_to(a.bundle) for p in a.bundle.rglob("*") if p.is_file()) \
        if a.bundle.is_dir() else [None]
    for rel in files:
        pa, pc = (a.bundle, c.bundle) if rel is None else (a.bundle / rel, c.bundle / rel)
        assert pa.read_bytes() == pc.read_bytes(), rel


@pytest.mark.skipif(not (sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"),
                    reason="glibc's malloc only")
def test_kernels_keep_the_arrays_they_free(tmp_path, monkeypatch):
    """The kernels run_pipeline's notebooks run in (alone, or a chain's) start with glibc's
    thresholds of analysis.core.memory. The oracle is the kernel's resident size after it frees a
    256 MB array: glibc's defaults hand it back at once, the thresholds keep it; and the same
    with ANALYSIS_KEEP_FREED_MEMORY=0, where the kernel must hand it back."""
    from analysis.core import memory

    src = tmp_path / "src"
    src.mkdir()
    _notebook(src / "m.ipynb", "x = 0",
              "import os, numpy as np\npage = os.sysconf('SC_PAGE_SIZE')\n"
              "rss = lambda: int(open('/proc/self/statm').read().split()[1]) * page / 2**20\n"
              "before = rss()\na = np.ones(256 * 2**20 // 8)\ndel a\nprint('KEPT', rss() - before)")
    monkeypatch.setattr(nr, "notebook_path", lambda name: src / f"{name}.ipynb")
    for k in (*memory.MALLOC_ENV, memory.OPT_OUT):  # set, then deleted: undone after the test
        monkeypatch.setenv(k, "")
        monkeypatch.delenv(k)
    kept = {}
    nr.execute_notebook("m", tmp_path / "alone", {})
    kept["alone"] = float(_printed(tmp_path / "alone" / "m.ipynb")[1]["KEPT"])
    with nr.ChainKernel() as kernel:
        nr.execute_notebook("m", tmp_path / "chain", {}, kernel=kernel)
    kept["chain"] = float(_printed(tmp_path / "chain" / "m.ipynb")[1]["KEPT"])
    monkeypatch.setenv(memory.OPT_OUT, "0")
    nr.execute_notebook("m", tmp_path / "off", {})
    kept["off"] = float(_printed(tmp_path / "off" / "m.ipynb")[1]["KEPT"])
    assert kept["alone"] > 200 and kept["chain"] > 200 and kept["off"] < 32, kept
    assert not any(k in os.environ for k in memory.MALLOC_ENV)  # this process's left as it was
