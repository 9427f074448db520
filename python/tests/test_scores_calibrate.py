"""endocp.scores and endocp.calibrate against h5py's read of the file, a recomputation of
the scores from the trajectories, brute-force order statistics and the endocp program."""
import importlib.util
import json
import math
import os

import numpy as np
import pytest

import endocp
from conftest import SOURCE_DIR, cli_message, run_cli

h5py = pytest.importorskip("h5py")


def reference_module():
    """tests/cli/calibrate_reference.py: the scores by explicit loops and the rank by a
    brute-force sum of binomial tails, with no endocp code."""
    path = os.path.join(SOURCE_DIR, "tests", "cli", "calibrate_reference.py")
    spec = importlib.util.spec_from_file_location("calibrate_reference", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_scores_equal_h5py_read_of_the_dataset(cv_file):
    u = endocp.scores(cv_file)
    with h5py.File(cv_file, "r") as f:
        stored = f["scores"][:]
    assert u.shape == (40, 3, 10) and u.dtype == np.float64
    assert np.array_equal(u, stored)


def test_scores_equal_a_recomputation_from_the_trajectories(cv_file):
    # U_{j,k} = max_t |Y_{t+k,j} - Yhat_{t+k|t,j}| over rows t with a finite prediction.
    with h5py.File(cv_file, "r") as f:
        offsets, state, pred = f["episode_offset"][:], f["state"][:], f["prediction"][:]
    u = endocp.scores(cv_file)
    h = pred.shape[2]
    for e in range(len(offsets) - 1):
        lo, hi = offsets[e], offsets[e + 1]
        for k in range(1, h + 1):
            t = np.arange(lo, hi - k)
            err = np.linalg.norm(state[t + k, :, :2] - pred[t, :, k - 1, :], axis=-1)  # (T, N)
            err = np.where(np.isnan(err), 0.0, err)
            want = err.max(axis=0) if len(t) else np.zeros(pred.shape[1])
            np.testing.assert_allclose(u[e, :, k - 1], want, rtol=1e-12, atol=0)


def test_scores_errors_carry_the_programs_messages(cv_file, data_dir):
    _, want = cli_message("calibrate", "--in", cv_file, "--group", "/nope")
    with pytest.raises(OSError) as e:
        endocp.scores(cv_file, group="/nope")
    assert str(e.value) == want
    not_hdf5 = data_dir / "not_hdf5.h5"
    not_hdf5.write_text("plain text")
    _, want = cli_message("calibrate", "--in", not_hdf5)
    with pytest.raises(OSError) as e:
        endocp.scores(str(not_hdf5))
    assert str(e.value) == want


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -0.5])
def test_stored_scores_that_are_not_distances_are_refused(cv_file, data_dir, value):
    # Written through h5py, so every checksum is intact: the value itself is refused.
    bad = data_dir / "bad_scores.h5"
    bad.write_bytes(open(cv_file, "rb").read())
    with h5py.File(bad, "r+") as f:
        f["scores"][3, 1, 4] = value
    with pytest.raises(OSError) as e:
        endocp.scores(str(bad))
    assert "dataset '/scores': episode 3 holds U[1][5]" in str(e.value)
    assert "finite and >= 0" in str(e.value)


def brute_force_q(u, p, joint):
    """q[j, k] = the p-th smallest score of column (j, k), by a full sort."""
    k_count, n, h = u.shape
    cols = np.repeat(u.max(axis=1, keepdims=True), n, axis=1) if joint else u
    if p > k_count:
        return np.full((n, h), np.inf)
    return np.sort(cols, axis=0)[p - 1]


@pytest.mark.parametrize("k_count,eps,delta", [(200, 0.15, 0.01), (57, 0.2, 0.05),
                                               (1000, 0.05, 0.1), (10, 0.15, 0.01)])
@pytest.mark.parametrize("score", ["per-agent", "joint"])
def test_calibrate_equals_brute_force_order_statistic(k_count, eps, delta, score):
    rng = np.random.default_rng(k_count)
    u = rng.gamma(2.0, 0.3, size=(k_count, 3, 4))
    u[: k_count // 3, 1, 2] = 0.5  # ties
    r = endocp.calibrate(u, eps, delta, score=score)
    p = reference_module().conditional_rank(k_count, eps, delta)
    assert (r["K"], r["p"], r["v"]) == (k_count, p, k_count + 1 - p)
    assert r["too_small"] == (p > k_count)
    assert math.isclose(r["eps_effective"], r["v"] / (k_count + 1), rel_tol=1e-15)
    assert np.array_equal(r["q"], brute_force_q(u, p, score == "joint"))
    assert (r["agents"], r["horizon"], r["eps"], r["delta"], r["score"]) == (3, 4, eps, delta, score)


@pytest.mark.parametrize("k_count,eps", [(200, 0.15), (57, 0.2), (19, 0.05), (10, 0.15), (99, 0.5)])
def test_calibrate_marginal_rank_is_the_counted_order_statistic(k_count, eps):
    rng = np.random.default_rng(7 * k_count)
    u = rng.gamma(2.0, 0.3, size=(k_count, 2, 3))
    r = endocp.calibrate(u, eps, 0.01, rank="marginal")
    # The smallest integer p with p >= (K+1)(1-eps), counted up (in hundredths, exact).
    e100 = round(eps * 100)
    p = next(p for p in range(0, k_count + 3) if p * 100 >= (k_count + 1) * (100 - e100))
    assert (r["K"], r["p"], r["rank"]) == (k_count, p, "marginal")
    assert np.array_equal(r["q"], brute_force_q(u, p, False))
    with pytest.raises(ValueError, match="rank: expected 'pac' or 'marginal', got 'median'"):
        endocp.calibrate(u, eps, 0.01, rank="median")


def test_calibrate_rank_matches_scipy_beta_quantile():
    stats = pytest.importorskip("scipy.stats")
    for k_count, eps, delta in [(200, 0.15, 0.01), (500, 0.1, 0.05), (30, 0.3, 0.2)]:
        r = endocp.calibrate(np.zeros((k_count, 1, 1)), eps, delta)
        # v = the largest v with Beta^-1_{K+1-v, v}(delta) >= 1 - eps.
        v = max([v for v in range(1, k_count + 1)
                 if stats.beta.ppf(delta, k_count + 1 - v, v) >= 1 - eps], default=0)
        assert r["v"] == v, (k_count, eps, delta)


def test_calibrate_equals_the_programs_json(cv_file):
    status, out, err = run_cli("calibrate", "--in", cv_file, "--eps", "0.3", "--delta", "0.2",
                               "--json")
    assert status == 0, err
    doc = json.loads(out)
    r = endocp.calibrate(endocp.scores(cv_file), 0.3, 0.2)
    assert set(r) == set(doc)
    for key in ("K", "v", "p", "eps_effective", "too_small", "smallest_k", "agents", "horizon",
                "eps", "delta", "rank", "score"):
        assert r[key] == doc[key], key
    want = np.array([[np.inf if x is None else x for x in row] for row in doc["q"]])
    assert np.array_equal(r["q"], want)


def test_calibrate_too_small_set_gives_infinite_radii():
    r = endocp.calibrate(np.ones((5, 2, 3)), 0.15, 0.01)
    assert r["too_small"] and r["p"] == 6
    assert np.all(np.isinf(r["q"])) and r["q"].shape == (2, 3)


def test_calibrate_bad_inputs_raise_value_error(cv_file):
    u = np.ones((20, 2, 3))
    for option, kwargs in (("eps", dict(eps=1.5, delta=0.01)), ("delta", dict(eps=0.1, delta=0))):
        _, want = cli_message("calibrate", "--in", cv_file, f"--{option}", str(kwargs[option]))
        assert want.startswith(f"--{option}: ")
        with pytest.raises(ValueError) as e:
            endocp.calibrate(u, **kwargs)
        assert str(e.value) == want[2:]  # the same words, the parameter named without '--'
    with pytest.raises(ValueError, match=r"shape \(K, N, H\)"):
        endocp.calibrate(np.ones((20, 3)), 0.1, 0.01)
    with pytest.raises(ValueError, match="N >= 1"):
        endocp.calibrate(np.ones((20, 0, 3)), 0.1, 0.01)
    bad = u.copy()
    bad[4, 1, 2] = np.nan
    with pytest.raises(ValueError, match=r"scores\[4, 1, 2\] is not finite"):
        endocp.calibrate(bad, 0.1, 0.01)
    with pytest.raises(ValueError, match="bogus"):
        endocp.calibrate(u, 0.1, 0.01, score="bogus")
