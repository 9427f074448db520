"""endocp.train and endocp.reproduce against the endocp program: the same model and run files
byte for byte, the same messages for bad input, and the --json documents as dicts."""
import json

import pytest

import endocp
from conftest import cli_message, run_cli
from test_simulate import assert_same_file

TRAIN = {"epochs": 1, "hidden": 8, "layers": 1, "threads": 2}


def test_train_writes_the_programs_model_and_returns_its_document(cv_file, tmp_path):
    status, text, err = run_cli("train", "--data", cv_file, "--epochs", "1", "--hidden", "8",
                                "--layers", "1", "--threads", "1", "--no-progress", "--json",
                                "--test-episodes", "30:", "--episodes", "0:30",
                                "--out", tmp_path / "cli.h5")
    assert status == 0, err
    got = endocp.train({"data": cv_file, "episodes": "0:30", "test_episodes": "30:",
                        "out": str(tmp_path / "module.h5"), **TRAIN}, progress=False)
    assert_same_file(tmp_path / "cli.h5", tmp_path / "module.h5")
    want = json.loads(text)
    assert got["model"] == str(tmp_path / "module.h5")
    for key in ("episodes", "hidden", "layers", "best_epoch", "best_validation_loss_m2",
                "validation", "test"):
        assert got[key] == want[key], key
    losses = lambda doc: [(e["train_loss_m2"], e["validation_loss_m2"]) for e in doc["epochs"]]
    assert losses(got) == losses(want)


@pytest.mark.parametrize("options", [
    {"episodes": "0:100"},             # a range past the data's 40 episodes
    {"test_episodes": "1000:1200"},    # the README's example on a short file
    {"episodes": "0:30", "test_episodes": "20:"},  # overlapping ranges
    {"batch": 0},                      # a bound
])
def test_train_refuses_bad_ranges_before_training_with_the_programs_message(cv_file, tmp_path,
                                                                            options):
    args = ["train", "--data", cv_file, "--out", tmp_path / "cli.h5"]
    for key, value in options.items():
        args += [f"--{key.replace('_', '-')}", str(value)]
    status, want = cli_message(*args)
    assert status == 2
    with pytest.raises(ValueError) as e:
        endocp.train(dict(options, data=cv_file, out=str(tmp_path / "module.h5")), progress=False)
    assert str(e.value) == want
    assert not (tmp_path / "module.h5").exists() and not (tmp_path / "cli.h5").exists()


def test_train_needs_its_data():
    status, want = cli_message("train")
    assert status == 2 and "--data" in want
    with pytest.raises(ValueError, match="--data is required"):
        endocp.train({"epochs": 1})


SMALL_PROTOCOL = {"tune_episodes": 20, "cal_episodes": 20, "iteration_cal": 10,
                  "iteration_tune": 10, "test_episodes": 10, "train_epochs": 1,
                  "train_hidden": 4, "train_layers": 1, "eps": 0.3, "delta": 0.2,
                  "max_iterations": 1, "no_report": True}


def test_reproduce_writes_the_programs_run_file_and_returns_its_document(tmp_path):
    args = ["reproduce", "--no-progress", "--json", "--threads", "2", "--out", tmp_path / "cli.h5"]
    for key, value in SMALL_PROTOCOL.items():
        args += [f"--{key.replace('_', '-')}"] + ([] if value is True else [str(value)])
    status, text, err = run_cli(*args)
    assert status == 0, err
    got = endocp.reproduce(SMALL_PROTOCOL, out=str(tmp_path / "module.h5"), progress=False)
    assert_same_file(tmp_path / "cli.h5", tmp_path / "module.h5")
    want = json.loads(text)
    assert got["run_file"] == str(tmp_path / "module.h5")
    assert [m["name"] for m in got["methods"]] == [m["name"] for m in want["methods"]]
    assert got["methods"] == want["methods"]


def test_reproduce_refuses_a_bad_seed_list_with_the_programs_message(tmp_path):
    status, want = cli_message("reproduce", "--seeds", "3-1", "--out", tmp_path / "x.h5")
    assert status == 2
    with pytest.raises(ValueError) as e:
        endocp.reproduce({"seeds": ["3-1"], "out": str(tmp_path / "x.h5")})
    assert str(e.value) == want
