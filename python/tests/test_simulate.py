"""endocp.simulate against the endocp program: the same file byte for byte, the same
messages for bad input, nothing left behind, the summary as --json gives it; progress,
Ctrl-C and the GIL."""
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

import endocp
from conftest import cli_message, run_cli


def assert_same_file(made_by_program, made_by_module):
    """The two files hold the same bytes. Their provenance names the build, so a module and
    a program built from different commits (one target rebuilt alone) differ there first."""
    a, b = made_by_program.read_bytes(), made_by_module.read_bytes()
    if a == b:
        return
    try:
        import h5py
        with h5py.File(made_by_program, "r") as f, h5py.File(made_by_module, "r") as g:
            builds = f.attrs["git_commit"], g.attrs["git_commit"]
    except (ImportError, KeyError):
        builds = None
    assert builds is None or builds[0] == builds[1], (
        f"the program and the module are from different builds {builds}: rebuild both")
    assert a == b


def test_returns_the_summary_and_writes_the_programs_bytes(tmp_path):
    status, text, err = run_cli("simulate", "--agents", "2", "--episodes", "15", "--seed", "11",
                                "--q", "0.3", "--threads", "1", "--no-progress", "--json",
                                "--out", tmp_path / "cli.h5")
    assert status == 0, err
    out = str(tmp_path / "module.h5")
    got = endocp.simulate({"agents": 2, "episodes": 15, "seed": 11, "q": 0.3, "threads": 2,
                           "quiet": True, "out": out}, progress=False)
    assert got["output"] == out
    assert_same_file(tmp_path / "cli.h5", tmp_path / "module.h5")
    # The summary is the program's --json document: the same metrics of the same file.
    want = json.loads(text)
    for key in ("episodes", "agents", "solver", "predictor", "collision_rate", "success_rate",
                "episode_status", "solve_status"):
        assert got[key] == want[key], key


def test_list_values_keywords_and_underscores(tmp_path):
    q = [0.1 * k for k in range(1, 11)]
    status, _, err = run_cli("simulate", "--agents", "3", "--episodes", "6", "--q",
                             *map(repr, q), "--q-agent", "2=0.25", "--others-use-q",
                             "--no-progress", "--quiet", "--out", tmp_path / "cli.h5")
    assert status == 0, err
    endocp.simulate({"agents": 3, "q": q, "q_agent": ["2=0.25"], "others-use-q": True,
                     "ignore_others": False, "model": None},
                    episodes=6, quiet=True, out=tmp_path / "module.h5", progress=False)
    assert_same_file(tmp_path / "cli.h5", tmp_path / "module.h5")


def test_toml_config_file_with_keyword_overrides(tmp_path):
    config = tmp_path / "run.toml"
    config.write_text('[simulate]\nagents = 2\nepisodes = 9\nseed = 5\nquiet = true\n'
                      f'out = "{tmp_path / "from_file.h5"}"\n')
    status, _, err = run_cli("--config", config, "simulate", "--episodes", "4", "--no-progress",
                             "--out", tmp_path / "cli.h5")
    assert status == 0, err
    got = endocp.simulate(config, episodes=4, out=str(tmp_path / "module.h5"), progress=False)
    assert got["output"] == str(tmp_path / "module.h5")
    assert_same_file(tmp_path / "cli.h5", tmp_path / "module.h5")
    assert not (tmp_path / "from_file.h5").exists()
    # The file as an option, as the program takes --config after the command's name too.
    endocp.simulate({"config": config, "episodes": 4, "out": str(tmp_path / "option.h5")},
                    progress=False)
    assert_same_file(tmp_path / "cli.h5", tmp_path / "option.h5")
    assert endocp.simulate(config, progress=False)["output"] == str(tmp_path / "from_file.h5")
    assert (tmp_path / "from_file.h5").exists()


def test_print_config_prints_the_programs_text_and_returns_none(capfd, tmp_path):
    status, want, _ = run_cli("simulate", "--agents", "4", "--print-config")
    assert status == 0
    assert endocp.simulate({"agents": 4, "print_config": True}) is None
    assert capfd.readouterr().out == want
    assert os.listdir(tmp_path) == []
    assert "--json document" in endocp.simulate.__doc__


@pytest.mark.parametrize("options,error", [
    ({"agents": 0}, ValueError),                         # a bound
    ({"bogus": 1}, ValueError),                          # an unknown option
    ({"q": [0.1, 0.2]}, ValueError),                     # neither 1 nor H radii
    ({"q_agent": ["5=0.1"]}, ValueError),                # no agent 5
    ({"episode_range": "8:2"}, ValueError),              # a malformed range
    ({"predictor": "lstm"}, ValueError),                 # no --model
    ({"predictor": "lstm", "model": "missing.h5"}, ValueError),  # no such model file
    ({"out": "no/such/dir/x.h5"}, ValueError),           # an unwritable output
])
def test_bad_input_raises_with_the_programs_message(options, error, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = ["simulate", "--episodes", "3"]
    for key, value in options.items():
        args += [f"--{key.replace('_', '-')}", *(map(str, value) if isinstance(value, list)
                                                 else [str(value)])]
    status, want = cli_message(*args)
    assert status == (2 if error is ValueError else 1)
    with pytest.raises(error) as e:
        endocp.simulate(dict(options, episodes=3), progress=False)
    if "bogus" in options:  # no command line: the module names the key it does not know
        assert str(e.value) == "endocp.simulate(): 'bogus' is not an option of 'endocp simulate'"
        return
    pid = re.compile(r"tmp-[0-9]+-[0-9a-f]{16}")  # a temporary name: the pid and 64 random bits
    assert pid.sub("tmp-PID", str(e.value)) == pid.sub("tmp-PID", want)
    assert os.listdir(tmp_path) == []  # nothing half-written, by either


def test_bad_config_file_raises_with_the_programs_message(tmp_path):
    config = tmp_path / "bad.toml"
    config.write_text("[simulate]\nagents = 2\nepisodez = 3\n")
    status, want = cli_message("--config", config, "simulate")
    assert status == 2 and "episodez" in want
    with pytest.raises(ValueError) as e:
        endocp.simulate(config)
    assert str(e.value) == want
    status, want = cli_message("--config", tmp_path / "missing.toml", "simulate")
    assert status == 2
    with pytest.raises(ValueError) as e:
        endocp.simulate(tmp_path / "missing.toml")
    assert str(e.value) == want


def test_values_the_module_cannot_pass_raise_value_error():
    with pytest.raises(ValueError, match="simulate: agents: expected a number, string, path, bool or list"):
        endocp.simulate({"agents": object()})
    with pytest.raises(ValueError, match="both in the dict and as a keyword"):
        endocp.simulate({"episodes": 3}, episodes=4)
    with pytest.raises(ValueError, match="config must be a dict"):
        endocp.simulate(42)
    for name in ("--agents", "agents=2", "", "_agents"):
        with pytest.raises(ValueError, match="is not an option's long name"):
            endocp.simulate({name: 2})
    with pytest.raises(ValueError, match="a list item cannot be True or False"):
        endocp.simulate({"q": [True]})


@pytest.mark.parametrize("progress", [True, False])
def test_progress_flag(progress, tmp_path, capfd):
    got = endocp.simulate({"episodes": 5, "out": str(tmp_path / "p.h5")}, progress=progress)
    captured = capfd.readouterr()
    assert ("[progress] episodes 5/5" in captured.err) == progress
    assert got["episodes"] == 5
    assert "endocp simulate: 5 episodes" not in captured.out  # the summary is the dict


def test_gil_is_released_while_simulate_runs(tmp_path):
    beats = []
    stop = threading.Event()

    def heartbeat():
        while not stop.is_set():
            beats.append(time.monotonic())
            time.sleep(0.005)

    thread = threading.Thread(target=heartbeat)
    thread.start()
    try:
        start = time.monotonic()
        endocp.simulate({"agents": 3, "episodes": 150, "threads": 1, "quiet": True,
                         "out": str(tmp_path / "gil.h5")}, progress=False)
        end = time.monotonic()
    finally:
        stop.set()
        thread.join()
    assert end - start > 0.3, "the run is too short to tell"
    inside = [t for t in beats if start + 0.1 < t < end - 0.1]
    # While the call held the GIL no beat could be recorded (appending needs it): 0 beats.
    # Released, the thread beats every ~5 ms; a loaded machine (ctest -j) may slow it.
    assert len(inside) >= 5, (len(inside), end - start)


CTRL_C_SCRIPT = """
import sys, endocp
try:
    endocp.simulate({"agents": 2, "episodes": 400, "threads": 1, "checkpoint_episodes": 20,
                     "quiet": True, "out": sys.argv[1]}, progress=False)
except KeyboardInterrupt as e:
    print("KeyboardInterrupt:", e)
    sys.exit(5)
print("finished")
"""


def test_ctrl_c_stops_the_run_and_resume_finishes_it(tmp_path):
    out = tmp_path / "long.h5"
    child = subprocess.Popen([sys.executable, "-c", CTRL_C_SCRIPT, str(out)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    parts = tmp_path / "long.h5.parts"
    deadline = time.monotonic() + 60
    while not (parts.exists() and len(os.listdir(parts)) > 1) and time.monotonic() < deadline:
        time.sleep(0.05)  # wait for a committed checkpoint
    child.send_signal(signal.SIGINT)
    try:
        stdout, stderr = child.communicate(timeout=60)
    finally:
        if child.poll() is None:  # the signal did not stop it
            child.kill()
            child.wait()
    assert child.returncode == 5, (stdout, stderr)
    assert "KeyboardInterrupt: endocp simulate: interrupted" in stdout
    assert "stopping after the episodes in flight" in stderr
    assert not out.exists()  # nothing written to --out
    assert parts.is_dir()    # the checkpoints are kept for resume=True
    endocp.simulate({"agents": 2, "episodes": 400, "threads": 1, "checkpoint_episodes": 20,
                     "quiet": True, "out": str(out), "resume": True}, progress=False)
    assert not parts.exists()
    status, _, err = run_cli("simulate", "--agents", "2", "--episodes", "400", "--quiet",
                             "--no-progress", "--out", tmp_path / "whole.h5")
    assert status == 0, err
    assert_same_file(tmp_path / "whole.h5", out)


def test_calls_from_two_threads_both_finish_with_the_programs_bytes(tmp_path):
    status, _, err = run_cli("simulate", "--agents", "2", "--episodes", "30", "--seed", "4",
                             "--quiet", "--no-progress", "--out", tmp_path / "cli.h5")
    assert status == 0, err
    errors = []

    def run(name):
        try:
            endocp.simulate({"agents": 2, "episodes": 30, "seed": 4, "quiet": True,
                             "out": str(tmp_path / name)}, progress=False)
        except Exception as e:  # reported below, on the test's thread
            errors.append(e)

    threads = [threading.Thread(target=run, args=(f"t{i}.h5",)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    for i in range(2):
        assert_same_file(tmp_path / "cli.h5", tmp_path / f"t{i}.h5")


def test_a_file_name_that_is_not_utf8_keeps_its_bytes(tmp_path):
    name = os.fsdecode(b"run-\xff.h5")  # a str with a surrogate escape, as os.listdir gives
    got = endocp.simulate({"episodes": 3, "quiet": True, "out": str(tmp_path / name)},
                          progress=False)
    assert got["output"] == str(tmp_path / name)
    assert os.listdir(tmp_path) == [name]
    assert os.fsencode(name) in os.listdir(os.fsencode(tmp_path))
    assert endocp.scores(os.fsencode(got["output"])).shape == (3, 2, 10)  # bytes paths too
