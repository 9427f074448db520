"""Shared fixtures of the module's tests. ctest sets PYTHONPATH to the built module,
ENDOCP_BINARY to the endocp program (the independent side of many comparisons) and
ENDOCP_SOURCE_DIR to the source tree (tests/cli/calibrate_reference.py)."""
import os
import subprocess

import pytest

import endocp

BINARY = os.environ.get("ENDOCP_BINARY", "endocp")
SOURCE_DIR = os.environ.get("ENDOCP_SOURCE_DIR",
                            os.path.dirname(os.path.dirname(os.path.dirname(__file__))))


def run_cli(*args):
    """Runs the endocp program; returns (exit status, stdout, stderr)."""
    r = subprocess.run([BINARY, *map(str, args)], capture_output=True, text=True)
    return r.returncode, r.stdout, r.stderr


def cli_message(*args):
    """The exit status and error message of a failing endocp command: the first stderr
    line without its 'endocp <command>: error: ' or '...: failed: ' prefix."""
    status, _, err = run_cli(*args)
    assert status != 0, f"endocp {' '.join(map(str, args))} did not fail"
    line = err.strip().splitlines()[0]
    for mark in (": error: ", ": failed: "):
        if line.startswith("endocp ") and mark in line:
            line = line.split(mark, 1)[1]
            break
    return status, line


@pytest.fixture(scope="session")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("endocp")


@pytest.fixture(scope="session")
def cv_file(data_dir):
    """40 episodes of 3 agents with constant-velocity prediction, made by the module."""
    return endocp.simulate({"agents": 3, "episodes": 40, "seed": 7, "quiet": True,
                            "out": str(data_dir / "cv.h5")}, progress=False)["output"]


@pytest.fixture(scope="session")
def model_file(cv_file, data_dir):
    """A small LSTM trained by the endocp program on cv_file."""
    out = data_dir / "model.h5"
    status, _, err = run_cli("train", "--data", cv_file, "--epochs", "1", "--hidden", "8",
                             "--threads", "2", "--no-progress", "--quiet", "--out", out)
    assert status == 0, err
    return str(out)


@pytest.fixture(scope="session")
def lstm_file(model_file, data_dir):
    """12 episodes of 3 agents predicted by that LSTM, made by the endocp program."""
    out = data_dir / "lstm.h5"
    status, _, err = run_cli("simulate", "--agents", "3", "--episodes", "12", "--seed", "3",
                             "--predictor", "lstm", "--model", model_file, "--no-progress",
                             "--quiet", "--out", out)
    assert status == 0, err
    return str(out)
