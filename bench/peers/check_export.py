#!/usr/bin/python3
"""Checks an export of export_lstm_sequences against the episode set it came from, with
references computed here from the documented formulas (docs/predictor.md, "Features";
docs/file_format.md, "LSTM sequence exports"), not with endocp's code:

  - every agent-episode's frame rows equal the rotation by −θ_i(0) of the episode's states
    (position and the kinematic increment Δ v (cos θ, sin θ)), the agent first;
  - the training and validation episodes partition the training range, the validation
    share is round(fraction × E), and the test range is there whole, in order;
  - the initial model's input normalisation is the mean and sample std of the raw
    features over every row of every training agent-episode (std 1 for a constant one),
    and its output normalisation those of d_{t+1} − d_t.

  check_export.py SIM.h5 EXPORT.h5 TRAIN_BEGIN TRAIN_END TEST_BEGIN TEST_END VAL_FRACTION
Exit 0 if all hold, 1 with a message naming the first that does not.
"""
import sys

import h5py
import numpy as np


def frame_of(states, agent, dt):
    """(rows, N, 4) states of one episode in agent's frame, agent first, then the others."""
    c0, s0 = np.cos(states[0, agent, 2]), np.sin(states[0, agent, 2])
    order = [agent] + [j for j in range(states.shape[1]) if j != agent]
    q = states[:, order, :]
    wx = dt * q[..., 3] * np.cos(q[..., 2])
    wy = dt * q[..., 3] * np.sin(q[..., 2])
    return np.stack([c0 * q[..., 0] + s0 * q[..., 1], -s0 * q[..., 0] + c0 * q[..., 1],
                     c0 * wx + s0 * wy, -s0 * wx + c0 * wy], axis=-1)


def raw_features(fr):
    """Features of layout 1 with one neighbour slot (two agents): d, P, rel P, d_j, 1."""
    own, other = fr[:, 0], fr[:, 1]
    return np.concatenate([own[:, 2:4], own[:, 0:2], other[:, 0:2] - own[:, 0:2],
                           other[:, 2:4], np.ones((len(fr), 1))], axis=1)


def fail(message):
    print(f"check_export.py: {message}")
    sys.exit(1)


def main():
    sim_path, export_path = sys.argv[1], sys.argv[2]
    a, b, ta, tb = (int(v) for v in sys.argv[3:7])
    fraction = float(sys.argv[7])
    with h5py.File(sim_path) as sim, h5py.File(export_path) as ex:
        off = sim["episode_offset"][:]
        states = sim["state"]
        dt = float(sim.attrs["dt"]) if "dt" in sim.attrs else 0.1
        seq_off = ex["sequences/offset"][:]
        split = ex["sequences/split"][:]
        episode = ex["sequences/episode"][:]
        agent = ex["sequences/agent"][:]
        frame = ex["sequences/frame"]
        train = sorted(set(episode[split == 0]))
        val = sorted(set(episode[split == 1]))
        if sorted(train + val) != list(range(b - a)) or set(train) & set(val):
            fail("training and validation episodes do not partition the training range")
        if len(val) != round(fraction * (b - a)):
            fail(f"{len(val)} validation episodes, expected round({fraction} x {b - a})")
        if list(episode[split == 2][::2]) != list(range(tb - ta)):
            fail("the test range is not there whole and in order")
        rows_x, rows_y = [], []
        for s in range(len(split)):
            first = (a if split[s] < 2 else ta) + episode[s]
            ep = states[off[first]:off[first + 1]]
            want = frame_of(ep, agent[s], dt)
            got = frame[seq_off[s]:seq_off[s + 1]]
            if got.shape != want.shape or not np.allclose(got, want, rtol=0, atol=1e-12):
                fail(f"agent-episode {s} (split {split[s]}, episode {episode[s]}, agent "
                     f"{agent[s]}): frame rows differ from the episode set's states")
            if split[s] == 0:
                rows_x.append(raw_features(want))
                rows_y.append(np.diff(want[:, 0, 2:4], axis=0))
        x, y = np.concatenate(rows_x), np.concatenate(rows_y)
        sd = x.std(axis=0, ddof=1)
        sd[sd <= 1e-9] = 1.0
        nz = ex["initial_model/normalization"]
        for name, got, want in (("input_mean", nz["input_mean"][:], x.mean(axis=0)),
                                ("input_std", nz["input_std"][:], sd),
                                ("output_mean", nz["output_mean"][:], y.mean(axis=0)),
                                ("output_std", nz["output_std"][:], y.std(axis=0, ddof=1))):
            if not np.allclose(got, want, rtol=1e-9, atol=1e-12):
                fail(f"normalization/{name} {got} differs from the reference {want}")
    print(f"check_export.py: {export_path} agrees with {sim_path} ({len(split)} agent-episodes)")


if __name__ == "__main__":
    main()
