"""endocp.load_predictor(...).predict against the predictions the endocp program stored in
a `simulate --predictor lstm --model M` file, and its refusals of bad input."""
import numpy as np
import pytest

import endocp
from conftest import cli_message

h5py = pytest.importorskip("h5py")


def test_predict_equals_the_programs_stored_predictions(model_file, lstm_file):
    model = endocp.load_predictor(model_file)
    with h5py.File(lstm_file, "r") as f:
        offsets, state, stored = f["episode_offset"][:], f["state"][:], f["prediction"][:]
        assert f["predictor_failures"][:].sum() == 0  # else the file holds the fallback there
    horizon = stored.shape[2]
    for e in range(len(offsets) - 1):
        lo, hi = offsets[e], offsets[e + 1]
        got = model.predict(state[lo:hi], horizon=horizon)
        assert got.shape == (hi - lo, 3, horizon, 2)
        # Every row but the last has a decision; the last row's prediction is NaN in the file.
        assert np.array_equal(got[:-1], stored[lo:hi - 1]), f"episode {e}"
        assert np.all(np.isnan(stored[hi - 1]))


def test_predict_of_a_prefix_is_a_prefix_and_the_horizon_truncates(model_file, lstm_file):
    model = endocp.load_predictor(model_file)
    with h5py.File(lstm_file, "r") as f:
        lo, hi = f["episode_offset"][:2]
        history = f["state"][lo:hi]
    full = model.predict(history, horizon=10)
    assert np.array_equal(model.predict(history[:5], horizon=10), full[:5])
    assert np.array_equal(model.predict(history, horizon=4), full[:, :, :4])
    assert model.predict(history).shape[2] == 10  # the default, simulate's --horizon


def test_model_properties_are_the_training_options(model_file):
    model = endocp.load_predictor(model_file)
    assert (model.hidden, model.path) == (8, model_file)  # --hidden 8
    with h5py.File(model_file, "r") as f:
        assert model.hidden == f.attrs["hidden_size"]
        assert model.layers == f.attrs["num_layers"]
        assert model.neighbours == f.attrs["neighbours"]
        assert model.dt == f.attrs["dt"]


def test_load_predictor_errors_carry_the_programs_messages(tmp_path):
    missing = str(tmp_path / "missing.h5")
    _, want = cli_message("simulate", "--episodes", "1", "--predictor", "lstm", "--model", missing)
    assert want.startswith("--model: ")
    with pytest.raises(OSError) as e:
        endocp.load_predictor(missing)
    assert str(e.value) == want[len("--model: "):]


def test_predict_bad_input_raises_value_error(model_file):
    model = endocp.load_predictor(model_file)
    with pytest.raises(ValueError, match=r"shape \(T, N, 4\)"):
        model.predict(np.zeros((5, 2, 3)))
    with pytest.raises(ValueError, match=r"shape \(T, N, 4\)"):
        model.predict(np.zeros((5, 4)))
    with pytest.raises(ValueError, match="no step"):
        model.predict(np.zeros((0, 2, 4)))
    with pytest.raises(ValueError, match=r"N = 9 agents, expected 1..8"):
        model.predict(np.zeros((3, 9, 4)))
    for horizon in (0, 31):
        with pytest.raises(ValueError, match=f"horizon = {horizon}, expected 1..30"):
            model.predict(np.zeros((3, 2, 4)), horizon=horizon)
    bad = np.zeros((3, 2, 4))
    bad[2, 1, 3] = np.inf
    with pytest.raises(ValueError, match=r"history\[2, 1, 3\] is not finite"):
        model.predict(bad)
