#!/usr/bin/python3
"""The PyTorch peer of endocp's LSTM predictor (docs/performance.md, "PyTorch peer").

The same model as predictors/lstm_model.h: d stacked LSTM layers (gate rows i, f, g, o, one
bias per layer), a linear head predicting the change of the position increment, the
features of predictors/lstm_features.h (agent frame, K nearest neighbours re-sorted every
step), the normalisation and the recursive H-step roll-out loss of docs/predictor.md
(teacher-forced prefix from t = 0, a roll-out branch from every window's t), mini-batches
of agent-episodes, global-norm clipping and Adam with a per-epoch step decay, early
stopping on the validation loss.

It reads an export written by build/bench/export_lstm_sequences (the same agent-episodes,
split, normalisation and initial weights as `endocp train`; layout in docs/file_format.md)
and prints training windows/s, the held-out ADE/FDE and the inference time of one
H-step prediction of one agent. torch runs on 2 threads (intra-op) and 1 inter-op thread.

  /usr/bin/python3 bench/peers/torch_lstm.py seq.h5 [--epochs E] [--dtype float32|float64]
  /usr/bin/python3 bench/peers/torch_lstm.py seq.h5 --evaluate model.h5   # ADE of an endocp model

Needs Debian's python3-torch, python3-h5py and python3-numpy; without torch it says so and
exits 0 (a benchmark, not a test dependency).
"""

import argparse
import math
import sys
import time

try:
    import torch
except ImportError:
    print("torch_lstm.py: PyTorch is not installed (Debian: apt-get install python3-torch); "
          "skipping the PyTorch peer")
    sys.exit(0)
import h5py
import numpy as np

EXPORT_FORMAT = "endocp-lstm-sequences"
EXPORT_VERSION = 1
TRAIN, VALIDATION, TEST = 0, 1, 2


def fail(message):
    print(f"torch_lstm.py: {message}", file=sys.stderr)
    sys.exit(1)


# ------------------------------------------------------------------------------------------
# Data


class Sequence:
    """One agent-episode in its agent's frame: own (P, d) per row and the others'."""

    def __init__(self, frame):
        self.rows = frame.shape[0]
        self.own = frame[:, 0, :]        # (rows, 4): px, py, dx, dy
        self.others = frame[:, 1:, :]    # (rows, N - 1, 4)


def num_windows(rows, horizon, stride):
    last = rows - 1 - horizon  # largest t with t + H <= rows - 1
    return 0 if last < 0 else last // stride + 1


def read_model_group(group, dtype):
    """Weights and normalisation of an endocp model (docs/predictor.md, "Model file")."""
    layers = int(group.attrs["num_layers"])
    p = {
        "layers": layers,
        "hidden": int(group.attrs["hidden_size"]),
        "neighbours": int(group.attrs["neighbours"]),
        "W": [group[f"lstm/layer_{l}/w_input"][()] for l in range(layers)],
        "U": [group[f"lstm/layer_{l}/w_recurrent"][()] for l in range(layers)],
        "b": [group[f"lstm/layer_{l}/bias"][()] for l in range(layers)],
        "Wout": group["output/weight"][()],
        "bout": group["output/bias"][()],
    }
    norm = {k: torch.tensor(group[f"normalization/{k}"][()], dtype=dtype)
            for k in ("input_mean", "input_std", "output_mean", "output_std")}
    return p, norm


def read_export(path):
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        fail(f"{path}: cannot open: {e}")
    with f:
        if f.attrs.get("format") is None or f.attrs["format"] != EXPORT_FORMAT.encode() and \
                f.attrs["format"] != EXPORT_FORMAT:
            fail(f"{path}: attribute 'format': expected '{EXPORT_FORMAT}' "
                 "(written by export_lstm_sequences)")
        if int(f.attrs["format_version"]) != EXPORT_VERSION:
            fail(f"{path}: attribute 'format_version': this script reads {EXPORT_VERSION}, "
                 f"found {int(f.attrs['format_version'])}")
        settings = {k: f.attrs[k].item() for k in (
            "horizon", "window_stride", "history", "epochs", "batch_size", "learning_rate",
            "learning_rate_decay", "beta1", "beta2", "adam_epsilon", "clip_norm", "patience",
            "seed")}
        frame = f["sequences/frame"][()]
        offset = f["sequences/offset"][()]
        split = f["sequences/split"][()]
        sequences = {TRAIN: [], VALIDATION: [], TEST: []}
        for s in range(len(split)):
            sequences[int(split[s])].append(Sequence(frame[offset[s]:offset[s + 1]]))
        if settings["history"] != 0:
            fail(f"{path}: history = {settings['history']}: the peer back-propagates to the "
                 "episode start only (history 0)")
        return settings, sequences, path


# ------------------------------------------------------------------------------------------
# Model


class LstmPeer(torch.nn.Module):
    """predictors/lstm_model.h in torch: z = W x + U h + b, rows i, f, g, o."""

    def __init__(self, p, norm, dtype):
        super().__init__()
        t = lambda a: torch.nn.Parameter(torch.tensor(a, dtype=dtype))
        self.layers = p["layers"]
        self.hidden = p["hidden"]
        self.neighbours = p["neighbours"]
        self.W = torch.nn.ParameterList([t(w) for w in p["W"]])   # (4H, in_l)
        self.U = torch.nn.ParameterList([t(u) for u in p["U"]])   # (4H, H)
        self.b = torch.nn.ParameterList([t(b) for b in p["b"]])   # (4H)
        self.Wout = t(p["Wout"])                                  # (2, H)
        self.bout = t(p["bout"])                                  # (2)
        for k, v in norm.items():
            self.register_buffer(k, v)

    def cell(self, l, z, c_prev):
        """From pre-activations z (M, 4H): the new (h, c)."""
        i, f, g, o = z.chunk(4, dim=1)
        c = torch.addcmul(torch.sigmoid(f) * c_prev, torch.sigmoid(i), torch.tanh(g))
        return torch.sigmoid(o) * torch.tanh(c), c

    def head(self, h_top):
        """The change of the increment in m/step from the top hidden state (M, H)."""
        return torch.addmm(self.bout, h_top, self.Wout.t()) * self.output_std + self.output_mean

    def features(self, own_p, own_d, others):
        """Normalised features (M, F) of agents at own_p, own_d (M, 2) given the others'
        (M, N - 1, 4) points (lstm_features.h: nearest first, ties by index)."""
        parts = [own_d, own_p]
        no = others.shape[1]
        if self.neighbours > 0:
            rel = others[:, :, 0:2] - own_p.unsqueeze(1)            # (M, no, 2)
            if no > 1:
                dist = (rel * rel).sum(dim=2)
                order = torch.sort(dist, dim=1, stable=True).indices
                rel = torch.gather(rel, 1, order.unsqueeze(2).expand(-1, -1, 2))
                d_other = torch.gather(others[:, :, 2:4], 1, order.unsqueeze(2).expand(-1, -1, 2))
            else:
                d_other = others[:, :, 2:4]
            m = own_p.shape[0]
            for s in range(self.neighbours):
                if s < no:
                    parts += [rel[:, s], d_other[:, s], own_p.new_ones(m, 1)]
                else:
                    parts.append(own_p.new_zeros(m, 5))
        x = torch.cat(parts, dim=1)
        return (x - self.input_mean) / self.input_std

    def prefix(self, x):
        """Teacher-forced prefix over padded inputs x (B, T, F): per layer (h, c) (B, T, H)."""
        B, T, _ = x.shape
        states = []
        inp = x
        for l in range(self.layers):
            # One GEMM for the input projections of all steps; unbind (not proj[:, t]) so that
            # the backward pass stacks the steps' gradients instead of scattering each one.
            proj = torch.addmm(self.b[l], inp.reshape(B * T, -1), self.W[l].t()).view(B, T, -1)
            proj = proj.unbind(1)
            h = x.new_zeros(B, self.hidden)
            c = x.new_zeros(B, self.hidden)
            hs, cs = [], []
            Ut = self.U[l].t()
            for t in range(T):
                z = proj[t] if t == 0 else torch.addmm(proj[t], h, Ut)
                h, c = self.cell(l, z, c)
                hs.append(h)
                cs.append(c)
            hseq = torch.stack(hs, dim=1)
            states.append((hseq, torch.stack(cs, dim=1)))
            inp = hseq
        return states

    def roll_out(self, hc, own, others, horizon):
        """The H-step roll-out of lstm_predictor.h from per-layer states hc [(h, c) (M, H)]
        after observing own (M, 4) = (P, d) and others (M, N - 1, 4): Ŷ_1 … Ŷ_H (H, M, 2)."""
        p, d = own[:, 0:2], own[:, 2:4]
        ys = []
        y = p + d                                   # kinematic first step
        ys.append(y)
        d_next = d + self.head(hc[-1][0]) if horizon >= 2 else d
        state = list(hc)
        d = d_next
        for k in range(1, horizon):
            y_next = y + d
            if k <= horizon - 2:
                moved = torch.cat([others[:, :, 0:2] + k * others[:, :, 2:4], others[:, :, 2:4]], 2)
                inp = self.features(y, d, moved)
                for l in range(self.layers):
                    h_prev, c_prev = state[l]
                    z = torch.addmm(self.b[l], inp, self.W[l].t()) + h_prev @ self.U[l].t()
                    state[l] = self.cell(l, z, c_prev)
                    inp = state[l][0]
                d = d + self.head(inp)
            y = y_next
            ys.append(y)
        return torch.stack(ys, dim=0)

    def window_predictions(self, seqs, horizon, stride, dtype):
        """Ŷ (H, W, 2) and targets p_{t+k} (H, W, 2) of every window of `seqs`."""
        steps = [(num_windows(s.rows, horizon, stride) - 1) * stride + 1 for s in seqs]
        T = max(steps)
        F = self.W[0].shape[1]
        x = torch.zeros(len(seqs), T, F, dtype=dtype)
        own_t, others_t, target, flat = [], [], [], []
        for b, (s, n) in enumerate(zip(seqs, steps)):
            own = torch.from_numpy(s.own).to(dtype)
            oth = torch.from_numpy(s.others).to(dtype)
            x[b, :n] = self.features(own[:n, 0:2], own[:n, 2:4], oth[:n])
            times = torch.arange(0, n, stride)
            flat.append(b * T + times)
            own_t.append(own[times])
            others_t.append(oth[times])
            k = torch.arange(1, horizon + 1)
            target.append(own[times.unsqueeze(0) + k.unsqueeze(1), 0:2])  # (H, w, 2)
        flat = torch.cat(flat)
        states = self.prefix(x)
        hc = [(h.reshape(-1, self.hidden)[flat], c.reshape(-1, self.hidden)[flat]) for h, c in states]
        y = self.roll_out(hc, torch.cat(own_t), torch.cat(others_t), horizon)
        return y, torch.cat(target, dim=1)


def window_loss_sum(model, seqs, horizon, stride, dtype):
    """Σ_windows (1/H) Σ_k ‖Ŷ − p‖² and the window count."""
    y, target = model.window_predictions(seqs, horizon, stride, dtype)
    return ((y - target) ** 2).sum() / horizon, y.shape[1]


def evaluate(model, seqs, horizon, dtype, block=64):
    """ADE and FDE over every (agent-episode, t) with t + H <= last row, as EvaluatePredictor."""
    ade_sum, fde_sum, windows = 0.0, 0.0, 0
    with torch.no_grad():
        seqs = [s for s in seqs if num_windows(s.rows, horizon, 1) > 0]
        for i in range(0, len(seqs), block):
            y, target = model.window_predictions(seqs[i:i + block], horizon, 1, dtype)
            err = torch.linalg.vector_norm(y - target, dim=2)   # (H, W)
            ade_sum += err.mean(dim=0).sum().item()
            fde_sum += err[-1].sum().item()
            windows += err.shape[1]
    return ade_sum / windows, fde_sum / windows, windows


def validation_loss(model, seqs, horizon, dtype, block=64):
    total, windows = 0.0, 0
    with torch.no_grad():
        seqs = [s for s in seqs if num_windows(s.rows, horizon, 1) > 0]
        for i in range(0, len(seqs), block):
            loss, w = window_loss_sum(model, seqs[i:i + block], horizon, 1, dtype)
            total += loss.item()
            windows += w
    return total / windows if windows else float("nan")


# ------------------------------------------------------------------------------------------
# Training and the inference benchmark


def train(model, settings, sequences, dtype, epochs):
    H, stride = settings["horizon"], settings["window_stride"]
    items = [s for s in sequences[TRAIN] if num_windows(s.rows, H, stride) > 0]
    train_windows = sum(num_windows(s.rows, H, stride) for s in items)
    opt = torch.optim.Adam(model.parameters(), lr=settings["learning_rate"],
                           betas=(settings["beta1"], settings["beta2"]),
                           eps=settings["adam_epsilon"])
    rng = np.random.default_rng(settings["seed"])
    best, best_loss, since_best, rates = None, math.inf, 0, []
    for epoch in range(1, epochs + 1):
        start = time.perf_counter()
        for group in opt.param_groups:
            group["lr"] = settings["learning_rate"] * settings["learning_rate_decay"] ** (epoch - 1)
        order = rng.permutation(len(items))
        loss_sum, windows_sum = 0.0, 0
        for b0 in range(0, len(items), settings["batch_size"]):
            batch = [items[i] for i in order[b0:b0 + settings["batch_size"]]]
            opt.zero_grad(set_to_none=True)
            loss, w = window_loss_sum(model, batch, H, stride, dtype)
            (loss / w).backward()
            norm = torch.nn.utils.clip_grad_norm_(model.parameters(),
                                                  settings["clip_norm"] or math.inf)
            if torch.isfinite(norm):  # a non-finite batch gradient is skipped
                opt.step()
            loss_sum += loss.item()
            windows_sum += w
        val = validation_loss(model, sequences[VALIDATION], H, dtype)
        seconds = time.perf_counter() - start
        rates.append(train_windows / seconds)
        watched = val if not math.isnan(val) else loss_sum / windows_sum
        improved = watched < best_loss
        if improved:
            best_loss, since_best = watched, 0
            best = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            since_best += 1
        print(f"epoch {epoch:>3}/{epochs}  train {loss_sum / windows_sum:.6f} m^2  "
              f"val {val:.6f} m^2  {seconds:6.1f} s  {rates[-1]:8.0f} windows/s"
              f"{'  *best' if improved else ''}", flush=True)
        if since_best >= settings["patience"]:
            break
    if best is not None:
        model.load_state_dict(best)
    return rates, train_windows


def time_prediction(model, seq, horizon, history=30, blocks=40, block=50):
    """µs of one H-step prediction of one agent after `history` observed steps, as
    bench_lstm's BM_LstmPredict (the roll-out only; the observation step is not timed):
    the median over blocks of `block` calls of the process CPU time per call (CPU time, as
    Google Benchmark's CPU column, so that other work on the machine does not count)."""
    dtype = model.Wout.dtype
    own = torch.from_numpy(seq.own[:history]).to(dtype)
    oth = torch.from_numpy(seq.others[:history]).to(dtype)
    with torch.inference_mode():
        states = model.prefix(model.features(own[:, 0:2], own[:, 2:4], oth).unsqueeze(0))
        hc = [(h[:, -1], c[:, -1]) for h, c in states]
        now_own, now_oth = own[-1:], oth[-1:]
        for _ in range(50):
            model.roll_out(hc, now_own, now_oth, horizon)
        samples = []
        for _ in range(blocks):
            t0 = time.process_time_ns()
            for _ in range(block):
                model.roll_out(hc, now_own, now_oth, horizon)
            samples.append((time.process_time_ns() - t0) / block)
    return float(np.median(samples)) / 1000.0


def random_model_like(p, layers, hidden, rng):
    """A model of another shape with the export's features and normalisation (timing only)."""
    F = p["W"][0].shape[1]
    q = dict(p, layers=layers, hidden=hidden)
    q["W"] = [rng.uniform(-0.2, 0.2, (4 * hidden, F if l == 0 else hidden)) for l in range(layers)]
    q["U"] = [rng.uniform(-0.2, 0.2, (4 * hidden, hidden)) for _ in range(layers)]
    q["b"] = [np.zeros(4 * hidden) for _ in range(layers)]
    q["Wout"] = rng.uniform(-0.02, 0.02, (2, hidden))
    q["bout"] = np.zeros(2)
    return q


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Layout of the export: docs/file_format.md")
    ap.add_argument("export", help="HDF5 file written by build/bench/export_lstm_sequences")
    ap.add_argument("--epochs", type=int, default=None,
                    help="maximum epochs (default: the export's, i.e. endocp train's)")
    ap.add_argument("--dtype", choices=("float32", "float64"), default="float32",
                    help="precision of weights and activations (endocp trains in float64)")
    ap.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default 2)")
    ap.add_argument("--evaluate", metavar="MODEL",
                    help="only evaluate the held-out ADE/FDE of this endocp model file with the "
                         "torch forward pass (checks that the peer computes the same model)")
    ap.add_argument("--predict-shapes", default="1x32,2x32,2x64",
                    help="layers x hidden of the inference timings (default 1x32,2x32,2x64)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.set_num_interop_threads(1)
    dtype = torch.float32 if args.dtype == "float32" else torch.float64
    settings, sequences, path = read_export(args.export)
    H = settings["horizon"]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {args.dtype}; {path}: "
          f"{len(sequences[TRAIN])} train, {len(sequences[VALIDATION])} validation, "
          f"{len(sequences[TEST])} test agent-episodes, H = {H}")

    if args.evaluate:
        with h5py.File(args.evaluate, "r") as f:
            p, norm = read_model_group(f, dtype)
        model = LstmPeer(p, norm, dtype)
        ade, fde, windows = evaluate(model, sequences[TEST], H, dtype)
        print(f"endocp model {args.evaluate} through the torch forward pass: held-out "
              f"ADE {ade:.6f} m  FDE {fde:.6f} m  ({windows} windows)")
        return

    with h5py.File(path, "r") as f:
        p, norm = read_model_group(f["initial_model"], dtype)
    model = LstmPeer(p, norm, dtype)
    epochs = settings["epochs"] if args.epochs is None else args.epochs
    rates, train_windows = train(model, settings, sequences, dtype, epochs)
    ade, fde, windows = evaluate(model, sequences[TEST], H, dtype)
    print(f"RESULT train_windows_per_s {float(np.median(rates)):.0f} (median of {len(rates)} "
          f"epochs, {train_windows} windows each)")
    print(f"RESULT heldout_ade_m {ade:.6f} heldout_fde_m {fde:.6f} windows {windows}")
    rng = np.random.default_rng(1)
    seq = next(s for s in sequences[TEST] + sequences[TRAIN] if s.rows > 31)
    for shape in args.predict_shapes.split(","):
        layers, hidden = (int(v) for v in shape.split("x"))
        timed = LstmPeer(random_model_like(p, layers, hidden, rng), norm, dtype)
        print(f"RESULT predict_us {layers}x{hidden} {time_prediction(timed, seq, H):.1f}")


if __name__ == "__main__":
    main()
