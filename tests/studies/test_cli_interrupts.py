"""Ctrl-C at any moment of a command: one line, exit 130, nothing half written."""

import subprocess
import sys

import pytest

from studies.cli import main
from tests._helpers import write
from tests.studies.test_cli import ROOT_EXAMPLES

LONG = """
[trajectory]
kind = "paper"
time = { start = 0.0, stop = 20.0, step = 0.001 }
"""


#: Exit of an interrupted run: 130, or death by SIGINT (-2, what a shell shows as 130), which
#: Python chooses when a KeyboardInterrupt passed through code that a C extension ran at
#: import (Py_RunMain's exit_sigint). Either way after the one "interrupted" line.
INTERRUPTED = (130, -2)


def _interrupt(args, delay):
    """Run the CLI in a subprocess and send it SIGINT (a Ctrl-C) after ``delay`` s."""
    import signal
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "studies.cli", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(delay)
    finished = proc.poll() is not None
    if not finished:
        proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    return finished, proc.returncode, out, err


@pytest.mark.parametrize("delay", [0.4, 1.0, 2.0, 3.5, 5.0])
def test_ctrl_c_at_any_moment_is_one_line_and_exit_130(tmp_path, delay):
    case = write(tmp_path, LONG)
    out = tmp_path / "o"
    finished, code, stdout, err = _interrupt(["inverse-dynamics", case, "--out", out], delay)
    assert "Traceback" not in err and "Exception ignored" not in err, err
    if finished:  # the run ended before the signal: nothing to interrupt
        assert code == 0, err
        return
    assert code in INTERRUPTED, err
    if "interrupted" not in err:  # the signal came as Python exited, its work all done
        assert code == -2 and "wrote" in stdout and (out / "forces.csv").is_file()
        return
    assert err.strip().splitlines()[-1].startswith("interrupted"), err
    if "nothing of this run was kept" in err:
        assert not out.exists()  # the first run into it: it holds nothing
    # nothing half-written is left beside it
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".o.")] == []


@pytest.mark.parametrize("delay", [1.0, 1.2, 2.5])
def test_ctrl_c_during_a_plan_is_one_line(tmp_path, delay):
    plan = ROOT_EXAMPLES / "plan.toml"
    finished, code, stdout, err = _interrupt(["plan", plan, "--out", tmp_path / "o"], delay)
    assert "Traceback" not in err and "Exception ignored" not in err, err
    if not finished and code == 0:  # the signal landed as Python exited, past its last check
        assert "wrote" in stdout and "interrupted" not in err, err
        assert (tmp_path / "o" / "forces.csv").is_file()
        return
    assert code in ((0,) if finished else INTERRUPTED), err
    if not finished and "wrote" not in stdout:
        assert err.strip().splitlines()[-1].startswith("interrupted"), err


#: An optimal-control plan whose IPOPT solve lasts seconds (200 nodes with a jerk limit),
#: warm-started from TOPPRA: its log line (with -v) comes just before IPOPT starts.
OCP_PLAN = """
[mechanism]
preset = "wang2023"
[path]
kind = "waypoints"
points = [[1.24, 0.0, 0.0], [1.27, 0.01, 0.005], [1.30, 0.02, 0.01]]
[plan]
method = "ocp"
allocation = "dc"
nodes = 200
jerk = { 3z = 5.0 }
warm_start = "toppra"
"""


def test_ctrl_c_during_the_ocp_solve_is_an_interrupt_not_an_infeasible_plan(tmp_path):
    """CasADi turns the KeyboardInterrupt into an exception that IPOPT swallows
    (status NonIpopt_Exception_Thrown): the solver re-raises it after the solve."""
    import os
    import signal
    import time

    case = write(tmp_path, OCP_PLAN)
    args = ["-v", "plan", str(case), "--out", str(tmp_path / "o")]
    proc = subprocess.Popen(
        [sys.executable, "-m", "studies.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert proc.stderr is not None
        head = []
        for line in proc.stderr:  # the TOPPRA warm start is done: IPOPT starts next
            head.append(line)
            if "planner.toppra_" in line:
                break
        time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGINT)
        out, rest = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    err = "".join(head) + rest
    assert "KeyboardInterruptException" in err, err  # the signal did land in IPOPT
    assert proc.returncode in INTERRUPTED, err
    assert "Traceback" not in err and "infeasible" not in err, err
    assert err.strip().splitlines()[-1].startswith("interrupted"), err
    assert not (tmp_path / "o").exists()


def test_an_interrupt_python_cannot_raise_is_redelivered_to_the_run():
    # A Ctrl-C inside a callback (an import's module-lock callback, a finaliser) is
    # "ignored" by Python, which prints a traceback and carries on; main's hook re-sends it.
    import time
    from types import SimpleNamespace

    from studies.cli import _redeliver_interrupt

    ignored = SimpleNamespace(exc_type=KeyboardInterrupt, exc_value=KeyboardInterrupt())
    with pytest.raises(KeyboardInterrupt):
        _redeliver_interrupt(ignored)
        for _ in range(100):
            time.sleep(0.01)  # the interrupt arrives at the next check of the main thread


@pytest.mark.parametrize("wrapped", [True, False])
def test_a_ctrl_c_python_wraps_in_another_error_is_an_interruption(monkeypatch, capsys, wrapped):
    """A Ctrl-C during an import can surface as "RuntimeError: Error calling __set_name__"
    (a class body's descriptor): one line and exit 130, as any Ctrl-C; a RuntimeError of
    its own stays an error with its traceback."""
    import studies.cli as cli

    def raising(argv):
        if not wrapped:
            raise RuntimeError("a bug")

        class Descriptor:
            def __set_name__(self, owner, name):
                raise KeyboardInterrupt

        type("Axes", (), {"get_xticklabels": Descriptor()})
        return 0

    monkeypatch.setattr(cli, "_main", raising)
    if wrapped:
        assert main(["inverse-dynamics"]) == 130
        assert capsys.readouterr().err == "interrupted\n"
    else:
        with pytest.raises(RuntimeError, match="a bug"):
            main(["inverse-dynamics"])
