#!/usr/bin/python3
"""Write a small synthetic `endocp reproduce` run file (format "endocp-run", version 1).

The file follows the layout of the run file (root attributes, /sets/..., /predictors/...,
/methods/<m>/...) with tiny sizes, so that tools reading run files (endocp_report.py and
its ctest) can be developed and tested without running the experiment:

* N = 2 agents (or 3 with --agents 3), H = 10, Δ = 0.1 s, ε = 0.15, δ = 0.01, φ = 0.1;
* methods ncp, bcp, icp, iscp with 1, 2, 5 and 5 rows (R = 0, 1, 4, 4), and aci (the
  online baseline beyond the paper) with one row whose q is its mean radius;
* every episode set listed in the layout, each with 2 episodes of about 30 rows;
* NaN / +inf where the layout puts them: q_hat, delta_q, misdetection at row 0; w1, w1_norm
  and contraction for r < 2; one +inf in q_hat of ISCP row 4 (a "set too small" estimate,
  which the smoothing filter carries into q, delta_q and contraction of that row);
  the last row of every episode has NaN control and prediction.

The episode sets are simple geometric paths (start -> goal with a lateral detour that grows
with q), so the x-y figures look like the paper's Figure 2: NCP collides in test episode 1,
BCP dead-locks (timeout) in test episode 0. The per-set datasets (status, success,
deviation, scores, ...) are computed from those paths. The metrics in /methods/<m>/metrics
are the paper's table values (2 agents), not recomputed from the tiny sets; `episodes` and
`status_count` do match the sets. /predictors/* are placeholders with the attribute and
dataset names of an LSTM model file and tiny random weights; they are not a trained model.

The output depends only on the arguments: the same call writes the same data.

Usage: make_synthetic_run.py OUT.h5 [--agents 2|3]
"""

import argparse
import os
import sys
import zlib

import h5py
import numpy as np

HORIZON = 10
DT = 0.1
EPSILON = 0.15
DELTA = 0.01
PHI = 0.1
GAMMA = {"ncp": 0.0, "bcp": 1.0, "icp": 0.8, "iscp": 0.9, "aci": 1.0}
ROWS = {"ncp": 1, "bcp": 2, "icp": 5, "iscp": 5, "aci": 1}
EPISODES_PER_SET = 2
CIRCLE_RADIUS_M = 5.0
GOAL_RADIUS_M = 0.3
COLLISION_DISTANCE_M = 1.0
SEED = 20240601

STATUS_ENUM = {"all_at_goal": 0, "collision": 1, "timeout": 2, "non_finite_state": 3}
SOLVE_STATUS_ENUM = {"converged": 0, "acceptable": 1, "max_iterations": 2,
                     "numerical_failure": 3, "invalid_input": 4, "not_solved": 5}

# The paper's tables (2 agents): per row r, collision %, ego deviation m, other deviation m,
# misdetection % (NaN = "-"), nav time s, success %.
PAPER_METRICS = {
    "ncp": [(43.0, 0.12, 0.12, np.nan, 6.10, 57.0)],
    "bcp": [(43.0, 0.12, 0.12, np.nan, 6.10, 57.0),
            (0.0, 0.63, 0.08, 0.30, 7.64, 90.5)],
    "icp": [(42.5, 0.13, 0.12, np.nan, 6.04, 57.5),
            (0.0, 0.59, 0.09, 0.20, 7.56, 92.0),
            (6.5, 0.30, 0.08, 16.60, 6.68, 90.5),
            (2.5, 0.36, 0.08, 12.25, 6.78, 93.5),
            (0.5, 0.32, 0.08, 12.35, 6.67, 96.5)],
    "iscp": [(0.0, 0.00, 0.00, np.nan, 5.80, 20.0),
             (3.0, 0.56, 0.11, 16.00, 7.10, 88.0),
             (1.0, 0.45, 0.09, 5.90, 7.20, 93.5),
             (0.5, 0.40, 0.07, 3.00, 6.89, 94.5),
             (1.5, 0.29, 0.08, 4.10, 6.83, 97.0)],
}
# Not in the paper: made-up values of the same kind for the online baseline's one row.
PAPER_METRICS["aci"] = [(1.0, 0.30, 0.10, 2.0, 6.80, 80.0)]

PAPER_MISDETECTION_STEPS = {
    "icp": [[0.0, 0.0, 0.0, 0.0, 0.5, 1.0, 0.5, 0.0, 0.0, 0.0],
            [14.5, 17.5, 17.5, 17.5, 18.0, 16.5, 16.0, 16.0, 16.0, 16.5],
            [9.0, 11.0, 12.0, 12.5, 12.5, 13.0, 12.5, 13.0, 13.5, 13.5],
            [9.5, 12.0, 13.0, 13.0, 12.0, 12.5, 12.5, 13.0, 13.0, 13.0]],
    "iscp": [[14.5, 15.5, 14.5, 13.5, 15.5, 17.5, 16.5, 17.5, 17.5, 17.5],
             [6.0, 5.5, 5.0, 5.0, 5.0, 6.0, 6.0, 6.5, 7.0, 7.0],
             [4.0, 1.5, 2.0, 2.5, 3.0, 3.5, 3.0, 3.5, 3.5, 3.5],
             [3.5, 4.0, 5.0, 4.5, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0]],
    "bcp": [[0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.5, 0.5, 1.0]],
}

# Scale of the CP estimate q_hat^(r) per row (row 0 has none). The shape over k is shared.
QHAT_SCALE = {"bcp": [None, 1.7], "icp": [None, 1.6, 0.7, 0.9, 0.9],
              "iscp": [None, 1.2, 0.75, 0.78, 0.77]}


def fixed_string(text):
    """A fixed-length, NUL-padded string value (h5py stores numpy.bytes_ as fixed length)."""
    return np.bytes_(text.encode("utf-8"))


def fixed_string_array(texts):
    width = max(1, max(len(t.encode("utf-8")) for t in texts))
    return np.array([t.encode("utf-8") for t in texts], dtype=f"S{width}")


def rng_for(name, seed):
    """A generator that depends only on the run seed and a name (not on call order)."""
    return np.random.default_rng([seed, zlib.crc32(name.encode("utf-8"))])


def write_column(group, name, data, dtype=None):
    """A dataset on the row/episode axis: chunked, unlimited first axis, shuffle + deflate."""
    data = np.asarray(data, dtype=dtype)
    maxshape = (None,) + data.shape[1:]
    chunks = (max(1, min(1024, data.shape[0])),) + data.shape[1:]
    return group.create_dataset(name, data=data, dtype=dtype or data.dtype, maxshape=maxshape,
                                chunks=chunks, shuffle=True, compression="gzip",
                                compression_opts=4, track_times=False)


def write_plain(group, name, data, dtype=None):
    data = np.asarray(data, dtype=dtype)
    return group.create_dataset(name, data=data, dtype=dtype or data.dtype, track_times=False)


# ----------------------------------------------------------------------------- scenarios


def scenario(num_agents, episode, seed, name):
    """Start and goal positions (N, 2) on the circle; test episodes share one scenario each."""
    rng = rng_for(f"scenario/{name}/{episode}", seed)
    alpha0 = rng.uniform(0.0, 2.0 * np.pi)
    start_angle = alpha0 + 2.0 * np.pi * np.arange(num_agents) / num_agents
    start_angle = start_angle + rng.uniform(-0.1, 0.1, num_agents)
    goal_angle = start_angle + np.pi + rng.uniform(-0.1, 0.1, num_agents)
    unit = lambda a: np.stack([np.cos(a), np.sin(a)], axis=-1)  # noqa: E731
    return CIRCLE_RADIUS_M * unit(start_angle), CIRCLE_RADIUS_M * unit(goal_angle)


def agent_path(start, goal, detour, progress, reach_row, rows, wiggle):
    """Positions (rows, 2): start -> progress*(goal - start), with a detour to the right."""
    d = goal - start
    right = np.array([d[1], -d[0]]) / np.linalg.norm(d)
    t = np.arange(rows, dtype=float)
    u = np.clip(t / reach_row, 0.0, 1.0)
    s = progress * (3.0 * u ** 2 - 2.0 * u ** 3)  # smooth start and stop
    lateral = detour * np.sin(np.pi * s) + wiggle * np.sin(3.0 * np.pi * s)
    return start + s[:, None] * d + lateral[:, None] * right


def episode_states(start, goal, profile, rng):
    """State rows (T+1, N, 4) for one episode and its end status, following `profile`.

    profile: detour (N,) [m], progress (N,) fraction of the way, rows (int). The episode is
    cut at the first row where two agents are closer than the collision distance."""
    num_agents = start.shape[0]
    rows = profile["rows"]
    reach_row = rows - 1 if np.all(profile["progress"] >= 1.0) else int(0.6 * rows)
    xy = np.stack([agent_path(start[i], goal[i], profile["detour"][i], profile["progress"][i],
                              reach_row, rows, rng.uniform(-0.03, 0.03))
                   for i in range(num_agents)], axis=1)
    status = STATUS_ENUM["all_at_goal"] if np.all(profile["progress"] >= 1.0) \
        else STATUS_ENUM["timeout"]
    collided = np.zeros(num_agents, dtype=np.int8)
    for t in range(1, rows):
        close = [(i, j) for i in range(num_agents) for j in range(i + 1, num_agents)
                 if np.linalg.norm(xy[t, i] - xy[t, j]) < COLLISION_DISTANCE_M]
        if close:
            xy = xy[:t + 1]
            status = STATUS_ENUM["collision"]
            for i, j in close:
                collided[i] = collided[j] = 1
            break
    vel = np.gradient(xy, DT, axis=0) if len(xy) > 1 else np.zeros_like(xy)
    theta = np.arctan2(vel[..., 1], vel[..., 0])
    speed = np.linalg.norm(vel, axis=-1)
    state = np.concatenate([xy, theta[..., None], speed[..., None]], axis=-1)
    return state, status, collided


def predictions(state):
    """Constant-velocity predictions (T+1, N, H, 2); NaN on the final row."""
    k = np.arange(1, HORIZON + 1, dtype=float)[None, None, :, None]
    heading = np.stack([np.cos(state[..., 2]), np.sin(state[..., 2])], axis=-1)
    pred = state[:, :, None, 0:2] + k * DT * state[:, :, None, 3:4] * heading[:, :, None, :]
    pred[-1] = np.nan
    return pred


def episode_scores(state, pred):
    """U_{j,k} = max over rows t (with t + k in the episode) of |Y_{t+k,j} - Yhat_{k|t,j}|."""
    rows, num_agents = state.shape[0], state.shape[1]
    scores = np.zeros((num_agents, HORIZON))
    for k in range(1, HORIZON + 1):
        if rows - k <= 0:
            continue
        err = np.linalg.norm(state[k:, :, 0:2] - pred[:rows - k, :, k - 1, :], axis=-1)
        scores[:, k - 1] = err.max(axis=0)
    return scores


def segment_distance(points, a, b):
    d = b - a
    s = np.clip(((points - a) @ d) / (d @ d), 0.0, 1.0)
    return np.linalg.norm(points - (a + s[:, None] * d), axis=1)


def write_set(root, path, description, q, uses_cp, profiles, seed, scenario_name):
    """Write one episode set group with the datasets of an `endocp simulate` file + scores."""
    num_agents = q.shape[0]
    columns = {k: [] for k in ("state", "prediction", "status", "collided", "reached_goal",
                               "nav_time", "deviation", "success", "start", "goal", "scores",
                               "min_distance")}
    offsets = [0]
    rng = rng_for(f"set/{path}", seed)
    for e, profile in enumerate(profiles):
        start, goal = scenario(num_agents, e, seed, scenario_name)
        state, status, collided = episode_states(start, goal, profile, rng)
        pred = predictions(state)
        dist_goal = np.linalg.norm(state[:, :, 0:2] - goal[None], axis=-1)
        inside = dist_goal <= GOAL_RADIUS_M
        reached = inside.any(axis=0)
        nav_time = np.where(reached, inside.argmax(axis=0) * DT, np.nan)
        pair_d = [np.linalg.norm(state[1:, i, 0:2] - state[1:, j, 0:2], axis=1)
                  for i in range(num_agents) for j in range(i + 1, num_agents)]
        columns["min_distance"].append(min(p.min() for p in pair_d) if len(state) > 1 else np.inf)
        columns["state"].append(state)
        columns["prediction"].append(pred)
        columns["status"].append(status)
        columns["collided"].append(collided)
        columns["reached_goal"].append(reached.astype(np.int8))
        columns["nav_time"].append(nav_time)
        columns["deviation"].append([segment_distance(state[:, i, 0:2], start[i], goal[i]).mean()
                                     for i in range(num_agents)])
        columns["success"].append(int(bool(reached[0]) and status in
                                      (STATUS_ENUM["all_at_goal"], STATUS_ENUM["timeout"])))
        columns["start"].append(start)
        columns["goal"].append(goal)
        columns["scores"].append(episode_scores(state, pred))
        offsets.append(offsets[-1] + len(state))

    g = root.create_group(path)
    g.attrs["num_agents"] = np.int32(num_agents)
    g.attrs["horizon"] = np.int32(HORIZON)
    g.attrs["dt"] = np.float64(DT)
    g.attrs["description"] = fixed_string(description)
    g.attrs["format_version"] = np.int32(3)

    state = np.concatenate(columns["state"])
    rows = state.shape[0]
    control = np.zeros((rows, num_agents, 2))
    solve_status = np.zeros((rows, num_agents), dtype=np.int8)
    solve_iterations = np.full((rows, num_agents), 12, dtype=np.int16)
    for end in offsets[1:]:
        control[end - 1] = np.nan
        solve_status[end - 1] = SOLVE_STATUS_ENUM["not_solved"]
        solve_iterations[end - 1] = 0
    num_episodes = len(profiles)
    write_column(g, "episode_offset", np.array(offsets, dtype=np.int64))
    write_column(g, "episode_index", np.arange(num_episodes, dtype=np.int64))
    write_column(g, "state", state, np.float64)
    write_column(g, "control", control, np.float64)
    write_column(g, "prediction", np.concatenate(columns["prediction"]), np.float64)
    write_column(g, "solve_status", solve_status,
                 h5py.enum_dtype(SOLVE_STATUS_ENUM, basetype="i1"))
    write_column(g, "solve_iterations", solve_iterations, np.int16)
    write_column(g, "slack", np.zeros((rows, num_agents)), np.float64)
    write_column(g, "status", np.array(columns["status"], dtype=np.int8),
                 h5py.enum_dtype(STATUS_ENUM, basetype="i1"))
    write_column(g, "success", columns["success"], np.int8)
    write_column(g, "collided", np.array(columns["collided"]), np.int8)
    write_column(g, "reached_goal", np.array(columns["reached_goal"]), np.int8)
    write_column(g, "nav_time", np.array(columns["nav_time"]), np.float64)
    write_column(g, "deviation", np.array(columns["deviation"]), np.float64)
    lengths = np.diff(offsets)
    write_column(g, "solver_failures", np.zeros((num_episodes, num_agents)), np.int32)
    write_column(g, "solves", np.repeat(lengths[:, None] - 1, num_agents, axis=1), np.int32)
    write_column(g, "min_distance", np.array(columns["min_distance"]), np.float64)
    write_column(g, "start", np.array(columns["start"]), np.float64)
    write_column(g, "goal", np.array(columns["goal"]), np.float64)
    write_column(g, "scores", np.array(columns["scores"]), np.float64)
    write_plain(g, "q", q, np.float64)
    write_plain(g, "uses_cp", uses_cp, np.int8)
    return np.array(columns["scores"]), np.array(columns["status"])


# ----------------------------------------------------------------------------- profiles


def test_profiles(num_agents, kind, q_level):
    """Per-episode path profiles of a test set. kind: 'ignore', 'ncp', 'bcp' or 'cp'."""
    def profile(detour_ego, detour_other, ego_progress=1.0, rows=30):
        detour = np.full(num_agents, detour_other)
        detour[0] = detour_ego
        progress = np.ones(num_agents)
        if ego_progress < 1.0:
            progress[:] = ego_progress
        return {"detour": detour, "progress": progress, "rows": rows}

    if kind == "ignore":                        # agents ignore each other
        return [profile(0.0, 0.0, rows=29), profile(0.0, 0.0, rows=31)]
    if kind == "ncp":                           # q = 0: small detours, collision in ep 1
        return [profile(0.6, 0.6, rows=30), profile(0.05, 0.05, rows=31)]
    if kind == "bcp":                           # large q: dead-lock in ep 0, wide detour in ep 1
        return [profile(0.4, 0.2, ego_progress=0.42, rows=40), profile(1.6, 0.45, rows=34)]
    detour = 0.5 + 0.45 * q_level
    return [profile(detour, 0.5, rows=30 + int(2 * q_level)),
            profile(detour, 0.5, rows=31 + int(2 * q_level))]


def cal_profiles(num_agents, name, seed, q_level):
    rng = rng_for(f"profiles/{name}", seed)
    out = []
    for _ in range(EPISODES_PER_SET):
        detour = rng.uniform(0.5, 0.9, num_agents) * (0.5 + q_level)
        out.append({"detour": detour, "progress": np.ones(num_agents),
                    "rows": int(rng.integers(28, 34))})
    return out


# ----------------------------------------------------------------------------- methods


def q_shape(seed):
    """The common shape of q over k = 1..H (growing with the prediction step) [m]."""
    k = np.arange(1, HORIZON + 1, dtype=float)
    return 0.25 + 0.09 * k + 0.01 * rng_for("q-shape", seed).standard_normal(HORIZON)


def method_radii(method, num_agents, calibrated, seed):
    """q (R+1, N, H) and q_hat (R+1, N, H) following the smoothing filter of Algorithm 1."""
    rows = ROWS[method]
    q = np.zeros((rows, num_agents, HORIZON))
    q_hat = np.zeros((rows, num_agents, HORIZON))
    q_hat[0] = np.nan
    if method == "ncp":
        return q, q_hat
    shape = q_shape(seed)
    if method == "aci":  # row 0 only: the mean of its online radii
        for j in calibrated:
            q[0, j] = 0.8 * shape
        return q, q_hat
    rng = rng_for(f"q/{method}", seed)
    gamma = GAMMA[method]
    for r in range(1, rows):
        for j in calibrated:
            q_hat[r, j] = QHAT_SCALE[method][r] * shape * (1.0 + 0.04 * j) \
                + 0.01 * rng.standard_normal(HORIZON)
        if method == "iscp" and r == 4:
            q_hat[r, calibrated[0], HORIZON - 1] = np.inf  # calibration set too small
        q[r] = (1.0 - gamma) * q[r - 1] + gamma * q_hat[r]
    return q, q_hat


def delta_q(q, q_hat, calibrated):
    """Delta q of Algorithm 1: max over calibrated agents of |q_hat^(r) - q^(r-1)|_2."""
    out = np.full(q.shape[0], np.nan)
    with np.errstate(invalid="ignore"):
        for r in range(1, q.shape[0]):
            out[r] = max(np.linalg.norm(q_hat[r, j] - q[r - 1, j]) for j in calibrated)
    return out


def wasserstein_1(a, b):
    """Empirical 1-Wasserstein distance between two 1-D samples (quantile functions)."""
    levels = np.linspace(0.0, 1.0, 201)
    return float(np.mean(np.abs(np.quantile(a, levels) - np.quantile(b, levels))))


def write_method(root, method, q, q_hat, calibrated, cal_scores, test_paths, test_stats):
    """Write /methods/<method>. cal_scores[r] = scores (E,N,H) of the calibration set of row
    r (None if none); test_stats[r] = end statuses of the test set of row r."""
    rows, num_agents, _ = q.shape
    g = root.create_group(f"/methods/{method}")
    dq = delta_q(q, q_hat, calibrated) if method != "ncp" else np.full(rows, np.nan)
    stop = next((r for r in range(1, rows) if dq[r] <= PHI), -1)
    g.attrs["gamma"] = np.float64(GAMMA[method])
    g.attrs["iterations"] = np.int32(rows - 1)
    g.attrs["stop_iteration"] = np.int32(stop)
    g.attrs["final_iteration"] = np.int32(stop if stop >= 0 else rows - 1)

    w1 = np.full((rows, num_agents, HORIZON), np.nan)
    for r in range(2, rows):
        if cal_scores[r] is not None and cal_scores[r - 1] is not None:
            for j in range(num_agents):
                for k in range(HORIZON):
                    w1[r, j, k] = wasserstein_1(cal_scores[r][:, j, k], cal_scores[r - 1][:, j, k])
    w1_norm = np.full(rows, np.nan)
    contraction = np.full(rows, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        for r in range(2, rows):
            w1_norm[r] = max(np.linalg.norm(w1[r, j]) for j in calibrated)
            contraction[r] = dq[r] / dq[r - 1]

    cal_size = 1000 if method == "bcp" else 250
    rank_k = np.array([0] + [cal_size] * (rows - 1), dtype=np.int64)
    eps_eff = np.array([0.0] + [EPSILON - 0.02] * (rows - 1))
    rank_p = np.array([0] + [int(np.ceil((cal_size + 1) * (1.0 - e))) for e in eps_eff[1:]],
                      dtype=np.int64)
    if method == "iscp":
        rank_p[4] = cal_size + 1  # the order statistic does not exist: q_hat = +inf
    rank_v = np.where(rank_k > 0, rank_k - rank_p + 1, 0).astype(np.int64)

    write_plain(g, "q", q, np.float64)
    write_plain(g, "q_hat", q_hat, np.float64)
    write_plain(g, "delta_q", dq, np.float64)
    write_plain(g, "w1", w1, np.float64)
    write_plain(g, "w1_norm", w1_norm, np.float64)
    write_plain(g, "contraction", contraction, np.float64)
    write_plain(g, "rank_k", rank_k, np.int64)
    write_plain(g, "rank_v", rank_v, np.int64)
    write_plain(g, "rank_p", rank_p, np.int64)
    write_plain(g, "eps_effective", eps_eff, np.float64)
    write_plain(g, "test_set", fixed_string_array(test_paths))

    table = np.array(PAPER_METRICS[method], dtype=float)
    m = g.create_group("metrics")
    write_plain(m, "collision", table[:, 0], np.float64)
    write_plain(m, "collision_episode", table[:, 0], np.float64)
    write_plain(m, "success", table[:, 5], np.float64)
    write_plain(m, "nav_time", table[:, 4], np.float64)
    write_plain(m, "ego_deviation", table[:, 1], np.float64)
    write_plain(m, "other_deviation", table[:, 2], np.float64)
    write_plain(m, "misdetection", table[:, 3], np.float64)
    steps = np.full((rows, HORIZON), np.nan)
    for r in range(1, rows):
        steps[r] = PAPER_MISDETECTION_STEPS[method][r - 1]
    write_plain(m, "misdetection_step", steps, np.float64)
    write_plain(m, "episodes", [len(s) for s in test_stats], np.int64)
    counts = np.array([np.bincount(s, minlength=4) for s in test_stats], dtype=np.int64)
    write_plain(m, "status_count", counts, np.int64)


def write_predictor(root, name, seed):
    """A placeholder with the names of an LSTM model file (tiny random weights)."""
    rng = rng_for(f"predictor/{name}", seed)
    g = root.create_group(f"/predictors/{name}")
    hidden, features = 2, 6
    for key, value in (("format", fixed_string("endocp-lstm-model")),
                       ("format_version", np.int32(1)), ("num_layers", np.int32(1)),
                       ("hidden_size", np.int32(hidden)), ("neighbours", np.int32(1)),
                       ("num_features", np.int32(features)),
                       ("feature_layout_version", np.int32(1)),
                       ("feature_layout", fixed_string("synthetic")),
                       ("gate_order", fixed_string("i,f,g,o")), ("dt", np.float64(DT)),
                       ("training", fixed_string("synthetic placeholder, not trained"))):
        g.attrs[key] = value
    write_plain(g, "normalization/input_mean", np.zeros(features))
    write_plain(g, "normalization/input_std", np.ones(features))
    write_plain(g, "normalization/output_mean", np.zeros(2))
    write_plain(g, "normalization/output_std", np.ones(2))
    write_plain(g, "lstm/layer_0/w_input", 0.1 * rng.standard_normal((4 * hidden, features)))
    write_plain(g, "lstm/layer_0/w_recurrent", 0.1 * rng.standard_normal((4 * hidden, hidden)))
    write_plain(g, "lstm/layer_0/bias", np.zeros(4 * hidden))
    write_plain(g, "output/weight", 0.1 * rng.standard_normal((2, hidden)))
    write_plain(g, "output/bias", np.zeros(2))


def write_run(path, num_agents, seed=SEED):
    calibrated = [1] if num_agents == 2 else list(range(num_agents))
    uses_cp = np.zeros(num_agents, dtype=np.int8)
    uses_cp[[0] if num_agents == 2 else slice(None)] = 1
    radii = {m: method_radii(m, num_agents, calibrated, seed) for m in ROWS}
    zero_q = np.zeros((num_agents, HORIZON))
    level = lambda q_row: float(np.mean(q_row[calibrated][np.isfinite(q_row[calibrated])]))  # noqa: E731

    tmp = f"{path}.tmp-{os.getpid()}"
    with h5py.File(tmp, "w") as f:
        config = (f'# synthetic run written by make_synthetic_run.py\nseed = {seed}\n'
                  f'[experiment]\nsetup = "paper-{num_agents}agent"\nhorizon = {HORIZON}\n'
                  f'epsilon = {EPSILON}\ndelta = {DELTA}\nphi = {PHI}\n'
                  f'goal-radius = {GOAL_RADIUS_M}\n')
        root_attrs = {
            "format": fixed_string("endocp-run"), "format_version": np.int32(3),
            "version": fixed_string("0.0.0-synthetic"), "git_commit": fixed_string("synthetic"),
            "config": fixed_string(config),  # the attribute endocp writes the config to
            "library_versions": fixed_string("synthetic (h5py=%s, numpy=%s)"
                                             % (h5py.__version__, np.__version__)),
            "seed": np.uint64(seed), "num_agents": np.int32(num_agents),
            "horizon": np.int32(HORIZON), "epsilon": np.float64(EPSILON),
            "delta": np.float64(DELTA), "phi": np.float64(PHI),
            "score_mode": fixed_string("per-agent"),
            "setup": fixed_string(f"paper-{num_agents}agent"),
            "calibrated_agents": np.array(calibrated, dtype=np.int32),
            "collision_unit": fixed_string("episode" if num_agents == 2 else "agent-episode"),
            "methods": fixed_string("ncp,bcp,icp,iscp,aci"),
        }
        for key, value in root_attrs.items():
            f.attrs[key] = value

        def test_set(set_path, desc, q_row, kind):
            return write_set(f, set_path, desc, q_row, uses_cp,
                             test_profiles(num_agents, kind, level(q_row) if kind == "cp" else 0),
                             seed, "test")

        def cal_set(set_path, desc, q_row):
            return write_set(f, set_path, desc, q_row, uses_cp,
                             cal_profiles(num_agents, set_path, seed, level(q_row)), seed, set_path)

        write_set(f, "/sets/bcp/tune", "pi(0), constant-velocity predictor", zero_q, uses_cp,
                  cal_profiles(num_agents, "/sets/bcp/tune", seed, 0.0), seed, "/sets/bcp/tune")
        bcp_cal, _ = cal_set("/sets/bcp/cal", "pi(0), BCP LSTM", zero_q)
        _, ncp_status = test_set("/sets/ncp/test", "test, pi(0), BCP LSTM", zero_q, "ncp")
        _, bcp_status = test_set("/sets/bcp/test", "test, pi(q_BCP), BCP LSTM",
                                 radii["bcp"][0][1], "bcp")

        q, q_hat = radii["ncp"]
        write_method(f, "ncp", q, q_hat, calibrated, [None], ["/sets/ncp/test"], [ncp_status])
        q, q_hat = radii["bcp"]
        write_method(f, "bcp", q, q_hat, calibrated, [None, bcp_cal],
                     ["/sets/ncp/test", "/sets/bcp/test"], [ncp_status, bcp_status])

        q, q_hat = radii["icp"]
        cal, paths, stats = [None], ["/sets/ncp/test"], [ncp_status]
        for r in range(1, ROWS["icp"]):
            base = f"/sets/icp/iter_{r}"
            cal.append(cal_set(f"{base}/cal", f"ICP calibration, pi(q^({r - 1}))", q[r - 1])[0])
            stats.append(test_set(f"{base}/test", f"ICP test, pi(q^({r}))", q[r], "cp")[1])
            paths.append(f"{base}/test")
        write_method(f, "icp", q, q_hat, calibrated, cal, paths, stats)

        q, q_hat = radii["iscp"]
        cal_set("/sets/iscp/iter_0/tune", "ISCP tuning, agents ignore each other", zero_q)
        _, status0 = test_set("/sets/iscp/iter_0/test", "ISCP test, agents ignore each other",
                              zero_q, "ignore")
        cal, paths, stats = [None], ["/sets/iscp/iter_0/test"], [status0]
        for r in range(1, ROWS["iscp"]):
            base = f"/sets/iscp/iter_{r}"
            cal_set(f"{base}/tune", f"ISCP training, pi(q^({r})), predictor {r}", q[r])
            cal.append(cal_set(f"{base}/cal", f"ISCP calibration, pi(q^({r - 1})), predictor {r}",
                               q[r - 1])[0])
            stats.append(test_set(f"{base}/test", f"ISCP test, pi(q^({r})), predictor {r}",
                                  q[r], "cp")[1])
            paths.append(f"{base}/test")
        write_method(f, "iscp", q, q_hat, calibrated, cal, paths, stats)

        q, q_hat = radii["aci"]
        _, aci_status = test_set("/sets/aci/test", "test, ACI radii online, BCP LSTM", q[0], "cp")
        write_method(f, "aci", q, q_hat, calibrated, [None], ["/sets/aci/test"], [aci_status])

        write_predictor(f, "bcp", seed)
        for r in range(1, ROWS["iscp"]):
            write_predictor(f, f"iscp_{r}", seed)
    os.replace(tmp, path)


def main(argv=None):
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="Writes a deterministic synthetic endocp-run file (see the module docstring).")
    parser.add_argument("out", help="output HDF5 file")
    parser.add_argument("--agents", type=int, choices=(2, 3), default=2,
                        help="number of agents: 2 (ego uses CP, agent 1 calibrated; default) "
                             "or 3 (every agent uses CP)")
    args = parser.parse_args(argv)
    out_dir = os.path.dirname(os.path.abspath(args.out))
    os.makedirs(out_dir, exist_ok=True)
    with np.errstate(invalid="ignore"):
        write_run(args.out, args.agents)
    return 0


if __name__ == "__main__":
    sys.exit(main())
