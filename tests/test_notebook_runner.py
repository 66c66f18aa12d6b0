"""Kernel-start retries of ``execute_notebook`` (issue 14): papermill's execute is replaced by a
scripted stand-in, so the oracle is the exact sequence of calls it saw and the files it wrote."""

from __future__ import annotations

import errno
import json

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
