#!/usr/bin/python3
"""Figures of any endocp episode file: a simulate file (one episode set at "/", a shard of
`simulate --episode-range` or a file of `endocp merge`) or an `endocp reproduce` run file
(episode sets under /sets/...). Started by `endocp plot`, which checks its options first;
it can also be run by hand.

Figures (PNG, plus one animation), written into DIR (default: <FILE stem>_plots/ beside
FILE), each under a temporary name and renamed when complete:

trajectories_ep<e>.png  for each chosen episode e (--episodes): the x-y path of every agent,
                        start, goal and goal region, end position, collided agents; at the
                        chosen time steps t (--steps) the agents' positions, the predictions
                        made at t for the next H steps, and around each other agent's predicted
                        position at step k a circle of radius d_safe + q[j,k] (the tightened
                        MPC constraint of the ego, agent 0: its centre must stay outside; q is
                        0 if the ego does not use CP). d_safe is `safe-distance` of the file's
                        stored config; when the file has none, the circles are q alone and the
                        legend says so. One subplot per episode set (run file: per method).
animation_ep<e>.gif     (or .mp4) one episode in motion (--animate, default the first chosen
                        episode): agents as discs of the collision diameter, their trails, the
                        predictions and the tightening circles at every frame. GIF needs
                        Pillow, MP4 needs ffmpeg on PATH; without them it is skipped with a
                        message naming what is missing.
scores[_<set>].png      the distribution of the nonconformity scores U[j,k] (dataset `scores`,
                        (E, N, H)) over every episode of the set, per prediction step k, one
                        subplot per predicted agent j whose radii some other agent plans with;
                        the set's q[j,k] marked, and the share of episodes with U > q per k
                        (the misdetection rate).
outcomes.png            per set: success, collision, all at goal, timeout, non-finite state,
                        ego at goal [% of episodes], solver failures [% of solves], predictor
                        failures [% of predictions], with the counts.

Sets of a run file (--set): each method's final test set by default
(/methods/<m>/test_set[final_iteration]); or groups under /sets named on the command line
(e.g. icp/iter_2/test), or `all`.

Exit status: 0 on success; 2 if FILE is missing, unreadable, not HDF5 or not an endocp
simulate or run file, or an option does not fit the file (--episodes out of range, an
unknown --set); 1 if a dataset or attribute is missing or malformed (the message names it).
Nothing is drawn before the whole file has been checked.

Run with Debian's /usr/bin/python3 (python3-h5py, python3-numpy, python3-matplotlib;
python3-pil for the GIF).
"""

import argparse
import dataclasses
import json
import os
import re
import shutil
import sys
import tempfile
import textwrap
from typing import Dict, List, Optional

import h5py
import numpy as np

import endocp_report as report  # the run-file reader and figure helpers shared with it
from endocp_report import RunDataError, RunFileError, as_text, require_attr

import matplotlib  # noqa: E402  (endocp_report has chosen the Agg backend)
from matplotlib.collections import PatchCollection  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Patch  # noqa: E402

READ_FORMAT_VERSIONS = range(2, report.RUN_FORMAT_VERSION + 1)
MAX_AGENTS, MAX_HORIZON, MAX_EPISODE_ROWS = 8, 30, 100_001  # the simulator's limits
MAX_READ_BYTES = 1 << 30     # a per-episode dataset larger than this is refused
MAX_TRAJECTORY_FIGURES = 200  # --episodes ranges beyond this are refused
MAX_FRAMES = 150             # the animation shows at most this many frames
MISDETECTION_TOLERANCE_M = 1e-9  # U > q + 1 nm, as the protocol counts (docs/file_format.md)
STATUS_ALL_AT_GOAL, STATUS_COLLISION, STATUS_TIMEOUT, STATUS_NON_FINITE = 0, 1, 2, 3
PROG = "endocp_plot.py"


class UsageError(Exception):
    """An option does not fit the file (exit status 2)."""


# ----------------------------------------------------------------------------- reading


@dataclasses.dataclass
class Episode:
    """One episode of a set, as the trajectory figures draw it."""
    index: int               # the run's episode number (episode_index)
    xy: np.ndarray           # (T+1, N, 2) positions [m]
    prediction: np.ndarray   # (T+1, N, H, 2) predicted positions [m]; NaN on the last row
    start: np.ndarray        # (N, 2)
    goal: np.ndarray         # (N, 2)
    collided: np.ndarray     # (N,) 0/1
    status: str


@dataclasses.dataclass
class EpisodeSet:
    path: str                # HDF5 group, "/" for a simulate file
    label: str               # for titles and legends
    name: str                # for file names ("" for a simulate file)
    num_agents: int
    horizon: int
    dt: float
    q: np.ndarray            # (N, H) [m]
    uses_cp: np.ndarray      # (N,) 0/1
    index: np.ndarray        # (E,) episode_index
    status: np.ndarray       # (E,) int
    status_labels: Dict[int, str]
    success: np.ndarray      # (E,)
    collided: np.ndarray     # (E, N)
    reached_goal: np.ndarray  # (E, N)
    solver_failures: np.ndarray  # (E, N)
    solves: np.ndarray       # (E, N)
    predictor_failures: Optional[np.ndarray]  # (E, N), None in files without it
    decision_rows: np.ndarray  # (E,) rows with a decision (T per episode)
    scores: np.ndarray       # (E, N, H) [m]
    episodes: Dict[int, Episode] = dataclasses.field(default_factory=dict)  # by index

    @property
    def num_episodes(self) -> int:
        return len(self.index)


@dataclasses.dataclass
class PlotFile:
    path: str
    kind: str                # "simulate file" or "run file"
    d_safe: Optional[float]  # [m], None if the config does not say
    collision_distance: float
    goal_radius: float
    epsilon: Optional[float]  # run files only
    sets: List[EpisodeSet]
    chosen: List[int]        # episode numbers of the trajectory figures


def dataset(group: h5py.Group, name: str, shape: tuple, optional: bool = False,
            read: bool = True):
    """group/name read whole (or, without `read`, the dataset itself) after checking its
    shape (None: any length) and size."""
    node = group.get(name)
    full = f"{group.name.rstrip('/')}/{name}"
    if not isinstance(node, h5py.Dataset):
        if optional:
            return None
        raise RunDataError(f"required dataset '{full}' is missing")
    ok = len(node.shape) == len(shape) and all(
        want is None or want == got for want, got in zip(shape, node.shape))
    if not ok:
        want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
        raise RunDataError(f"dataset '{full}' has shape {node.shape}, expected {want}")
    if node.size * node.dtype.itemsize > MAX_READ_BYTES:
        raise RunDataError(f"dataset '{full}' holds {node.size * node.dtype.itemsize} bytes, "
                           f"more than the {MAX_READ_BYTES} this tool reads")
    return node[()] if read else node


def int_attr(obj, name: str, lo: int, hi: int) -> int:
    value = int(np.asarray(require_attr(obj, name)).reshape(-1)[0])
    if not lo <= value <= hi:
        raise RunDataError(f"attribute '{name}' of '{obj.name}' is {value}, expected {lo}..{hi}")
    return value


def read_set(f: h5py.File, path: str, label: str, name: str) -> EpisodeSet:
    g = f[path]
    n = int_attr(g, "num_agents", 1, MAX_AGENTS)
    h = int_attr(g, "horizon", 1, MAX_HORIZON)
    dt = float(np.asarray(require_attr(g, "dt")).reshape(-1)[0])
    if not (np.isfinite(dt) and dt > 0):
        raise RunDataError(f"attribute 'dt' of '{g.name}' is {dt}, expected a positive number")
    offsets = dataset(g, "episode_offset", (None,)).astype(np.int64)
    lengths = np.diff(offsets)
    if len(offsets) < 2 or offsets[0] != 0 or (lengths <= 0).any() or \
            (lengths > MAX_EPISODE_ROWS).any():
        raise RunDataError(f"dataset '{g.name.rstrip('/')}/episode_offset' is not 0 followed by "
                           f"increasing row numbers (episodes of 1..{MAX_EPISODE_ROWS} rows)")
    for what, shape in (("state", (None, n, 4)), ("prediction", (None, n, h, 2))):
        node = g.get(what)
        if not isinstance(node, h5py.Dataset) or node.shape[1:] != shape[1:] or \
                node.shape[0] != offsets[-1]:
            found = "missing" if not isinstance(node, h5py.Dataset) else f"shape {node.shape}"
            raise RunDataError(f"dataset '{g.name.rstrip('/')}/{what}' is {found}, expected "
                               f"({offsets[-1]}, {', '.join(map(str, shape[1:]))})")
    e = len(offsets) - 1
    status_ds = g.get("status")
    for where in ("start", "goal"):  # read per episode by read_episode
        dataset(g, where, (e, n, 2), read=False)
    labels = dict(report.DEFAULT_STATUS_LABELS)
    if isinstance(status_ds, h5py.Dataset):
        enum = h5py.check_enum_dtype(status_ds.dtype)
        if enum:
            labels.update({int(v): k for k, v in enum.items()})
    return EpisodeSet(
        path=path, label=label, name=name, num_agents=n, horizon=h, dt=dt,
        q=dataset(g, "q", (n, h)).astype(float),
        uses_cp=dataset(g, "uses_cp", (n,)).astype(int),
        index=dataset(g, "episode_index", (e,)).astype(np.int64),
        status=dataset(g, "status", (e,)).astype(int), status_labels=labels,
        success=dataset(g, "success", (e,)).astype(int),
        collided=dataset(g, "collided", (e, n)).astype(int),
        reached_goal=dataset(g, "reached_goal", (e, n)).astype(int),
        solver_failures=dataset(g, "solver_failures", (e, n)).astype(np.int64),
        solves=dataset(g, "solves", (e, n)).astype(np.int64),
        predictor_failures=(lambda a: None if a is None else a.astype(np.int64))(
            dataset(g, "predictor_failures", (e, n), optional=True)),
        decision_rows=lengths - 1,
        scores=dataset(g, "scores", (e, n, h)).astype(float),
    )


def read_episode(f: h5py.File, s: EpisodeSet, position: int) -> Episode:
    g = f[s.path]
    offsets = g["episode_offset"]
    begin, end = int(offsets[position]), int(offsets[position + 1])
    return Episode(
        index=int(s.index[position]),
        xy=g["state"][begin:end, :, 0:2].astype(float),
        prediction=g["prediction"][begin:end].astype(float),
        start=g["start"][position].astype(float),
        goal=g["goal"][position].astype(float),
        collided=s.collided[position],
        status=s.status_labels.get(int(s.status[position]), f"status {int(s.status[position])}"))


def default_run_sets(f: h5py.File) -> List[tuple]:
    """(path, label, name) of each method's final test set, in the report's method order."""
    groups = f.get("/methods")
    if not isinstance(groups, h5py.Group):
        raise RunDataError("required group '/methods' is missing")
    out = []
    for m in report.METHOD_ORDER:
        if m not in groups:
            continue
        g = groups[m]
        final = int(require_attr(g, "final_iteration"))
        paths = [as_text(p) for p in report.require_dataset(f, f"/methods/{m}/test_set", (None,))]
        if not 0 <= final < len(paths):
            raise RunDataError(f"attribute 'final_iteration' of '/methods/{m}' is {final}, "
                               f"outside the rows 0..{len(paths) - 1}")
        label = f"{report.METHOD_LABELS.get(m, m.upper())} (r = {final})"
        out.append((paths[final], label, m))
    if not out:
        raise RunDataError("no method group under /methods")
    return out


def all_run_sets(f: h5py.File) -> List[str]:
    """Every group under /sets that holds an episode set (an episode_offset dataset)."""
    found = []
    sets = f.get("/sets")
    if isinstance(sets, h5py.Group):
        sets.visititems(lambda name, obj: found.append(name) if isinstance(obj, h5py.Group)
                        and isinstance(obj.get("episode_offset"), h5py.Dataset) else None)
    return sorted(found)


def file_kind(f: h5py.File, path: str) -> str:
    fmt = as_text(f.attrs["format"]) if "format" in f.attrs else ""
    version = f.attrs.get("format_version")
    if fmt == report.RUN_FORMAT:
        kind = "run file"
    elif fmt == "" and isinstance(f.get("/episode_offset"), h5py.Dataset):
        kind = "simulate file"
    else:
        what = f"its root attribute 'format' is '{fmt}'" if fmt else \
            "it has neither the root attribute format = 'endocp-run' nor an episode set at '/'"
        raise RunFileError(f"{path}: not an endocp simulate or run file ({what})")
    if version is None or int(np.asarray(version).reshape(-1)[0]) not in READ_FORMAT_VERSIONS:
        found = "missing" if version is None else int(np.asarray(version).reshape(-1)[0])
        raise RunFileError(f"{path}: format_version {found} is not one this tool reads "
                           f"({', '.join(map(str, READ_FORMAT_VERSIONS))})")
    return kind


def open_file(path: str) -> h5py.File:
    if not os.path.exists(path):
        raise RunFileError(f"{path}: no such file")
    if not os.path.isfile(path):
        raise RunFileError(f"{path}: not a regular file")
    try:
        return h5py.File(path, "r")
    except OSError as err:
        raise RunFileError(f"{path}: cannot open as HDF5 ({err})") from None


def episode_positions(s: EpisodeSet, first: int, end: Optional[int], option: str) -> List[int]:
    """Positions in s of the episodes numbered first..end-1 (end None: to the last); `option`
    is the option and value to name when they are not all there."""
    lo, hi = int(s.index.min()), int(s.index.max())
    last = hi if end is None else end - 1
    where = {int(v): p for p, v in enumerate(s.index)}
    if first not in where or last not in where or last < first:
        held = f"episodes {lo}..{hi}" if hi > lo else f"episode {lo}"
        raise UsageError(f"{option} is outside the {s.num_episodes} episodes of {s.label} "
                         f"({held})")
    wanted = [v for v in range(first, last + 1) if v in where]
    return [where[v] for v in wanted]


def load(path: str, args) -> PlotFile:
    """Read and check everything the figures need before any figure is drawn."""
    with open_file(path) as f:
        kind = file_kind(f, path)
        cfg = report.config_values(f)
        if kind == "simulate file":
            chosen = [("/", "simulate", "")]
            if args.set:
                raise UsageError("--set applies to run files; a simulate file has one set at '/'")
        elif not args.set:
            chosen = default_run_sets(f)
        else:
            available = all_run_sets(f)
            names = available if args.set == ["all"] else [s.strip("/") for s in args.set]
            for name in names:
                if name not in available:
                    raise UsageError(f"--set '{name}': no episode set /sets/{name} in {path} "
                                     f"(sets: {', '.join(available)})")
            chosen = [(f"/sets/{n}", n, n) for n in dict.fromkeys(names)]
        sets = []
        for set_path, label, name in chosen:
            if not isinstance(f.get(set_path), h5py.Group):
                raise RunDataError(f"required group '{set_path}' is missing")
            sets.append(read_set(f, set_path, label, name))
        chosen = set()
        for s in sets:
            if args.episode_range is None:  # the first two episodes of the set
                positions = list(range(min(2, s.num_episodes)))
            else:
                first, end = args.episode_range
                positions = episode_positions(
                    s, first, end, f"--episodes {first}:{'' if end is None else end}")
                if len(positions) > MAX_TRAJECTORY_FIGURES:
                    raise UsageError(f"--episodes {first}:{'' if end is None else end} chooses "
                                     f"{len(positions)} episodes; draw at most "
                                     f"{MAX_TRAJECTORY_FIGURES} per call")
            chosen.update(int(s.index[p]) for p in positions)
            if args.animate is not None:
                positions += [p for p in episode_positions(s, args.animate, args.animate + 1,
                                                           f"--animate {args.animate}")
                              if p not in positions]
            for p in positions:
                ep = read_episode(f, s, p)
                s.episodes[ep.index] = ep
        d_safe = cfg.get("safe-distance")
        return PlotFile(
            path=path, kind=kind,
            d_safe=float(d_safe) if isinstance(d_safe, (int, float)) else None,
            collision_distance=float(cfg.get("collision-distance", 1.0)),
            goal_radius=report.goal_radius(cfg),
            epsilon=float(f.attrs["epsilon"]) if kind == "run file" and "epsilon" in f.attrs
            else None,
            sets=sets, chosen=sorted(chosen))


# ----------------------------------------------------------------------------- drawing


def agent_colours(n: int):
    return [matplotlib.colormaps["tab10"](i % 10) for i in range(n)]


def tightening(pf: PlotFile, s: EpisodeSet) -> np.ndarray:
    """(N, H) radius of the ego's constraint around agent j's predicted position [m]."""
    q = s.q * (1.0 if s.uses_cp[0] else 0.0)
    return q + (pf.d_safe if pf.d_safe is not None else 0.0)


def tightening_label(pf: PlotFile, s: EpisodeSet) -> str:
    q_word = "q[j,k]" if s.uses_cp[0] else "0 (the ego does not use CP)"
    if pf.d_safe is None:
        return f"circles: radius {q_word} around agent j's prediction (d_safe is not in the file)"
    return f"circles: d_safe + {q_word}, d_safe = {pf.d_safe:g} m (the ego's centre stays out)"


def auto_steps(ep: Episode, horizon: int) -> List[int]:
    """Three decision rows leading to the ego's closest approach to another agent."""
    t_last = len(ep.xy) - 2
    if t_last < 0:
        return []
    if ep.xy.shape[1] > 1:
        d = np.linalg.norm(ep.xy[:, 1:, :] - ep.xy[:, :1, :], axis=-1).min(axis=1)
        d = np.where(np.isfinite(d), d, np.inf)
        t_close = int(np.argmin(d[: t_last + 1]))
    else:
        t_close = t_last
    steps = [max(0, min(t_last, t_close - m * horizon)) for m in (2, 1, 0)]
    return sorted(set(steps))


def draw_predictions(ax, pf: PlotFile, s: EpisodeSet, ep: Episode, t: int, colours,
                     alpha: float = 1.0) -> List:
    """Predictions made at row t and the circles around the other agents' ones."""
    artists = []
    radius = tightening(pf, s)
    patches, faces = [], []
    for j in range(s.num_agents):
        pred = ep.prediction[t, j]
        if not np.isfinite(pred).all():
            continue
        path = np.vstack([ep.xy[t, j], pred])
        artists += ax.plot(path[:, 0], path[:, 1], linestyle="--", linewidth=1.0,
                           color=colours[j], alpha=alpha, marker=".", markersize=3)
        if j == 0:
            continue
        for k in range(s.horizon):
            if np.isfinite(radius[j, k]) and radius[j, k] > 0:
                patches.append(Circle(tuple(pred[k]), radius[j, k]))
                faces.append(colours[j])
    if patches:
        coll = PatchCollection(patches, facecolor=[(*c[:3], 0.04 * alpha) for c in faces],
                               edgecolor=[(*c[:3], 0.35 * alpha) for c in faces], linewidth=0.6)
        ax.add_collection(coll)
        artists.append(coll)
    return artists


def draw_paths(ax, pf: PlotFile, s: EpisodeSet, ep: Episode, colours):
    for i in range(s.num_agents):
        c = colours[i]
        ax.plot(ep.xy[:, i, 0], ep.xy[:, i, 1], color=c, linewidth=2.0)
        ax.plot(*ep.start[i], marker="o", markersize=8, color=c, markeredgecolor="black")
        ax.plot(*ep.goal[i], marker="*", markersize=13, color=c, markeredgecolor="black")
        ax.add_patch(Circle(tuple(ep.goal[i]), pf.goal_radius, fill=False, edgecolor=c,
                            linestyle="--", linewidth=1.2))
        last = ep.xy[np.isfinite(ep.xy[:, i]).all(axis=1), i]
        if len(last):
            ax.plot(*last[-1], marker="s", markersize=6, color=c, markeredgecolor="black")
            if ep.collided[i]:
                ax.plot(*last[-1], marker="X", markersize=15, color="red",
                        markeredgecolor="black")


def end_text(s: EpisodeSet, ep: Episode) -> str:
    seconds = (len(ep.xy) - 1) * s.dt
    if ep.status == report.DEFAULT_STATUS_LABELS[STATUS_COLLISION]:
        return f"COLLISION at {seconds:.1f} s"
    return f"end: {ep.status}, {seconds:.1f} s"


def frame_axes(ax, xlim, ylim):
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)


def grid(n: int):
    ncols = 2 if n == 4 else min(n, 3)
    return -(-n // ncols), ncols


def figure_trajectories(pf: PlotFile, index: int, steps_opt, warnings) -> Figure:
    sets = [s for s in pf.sets if index in s.episodes]
    nrows, ncols = grid(len(sets))
    fig = Figure(figsize=(5.6 * ncols + 3.2, 5.6 * nrows + 0.8), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    xlim, ylim = report.trajectory_limits([s.episodes[index] for s in sets], pf.goal_radius)
    colours = agent_colours(sets[0].num_agents)
    shown_steps = set()
    for ax, s in zip(axes, sets):
        ep = s.episodes[index]
        draw_paths(ax, pf, s, ep, colours)
        t_last = len(ep.xy) - 2
        steps = auto_steps(ep, s.horizon) if steps_opt is None else \
            [t for t in steps_opt if t <= t_last]
        if steps_opt is not None and len(steps) < len(steps_opt):
            warnings.append(f"--steps: episode {index} of {s.label} has decisions at rows "
                            f"0..{t_last} only; later steps are left out")
        for t in steps:
            draw_predictions(ax, pf, s, ep, t, colours)
            for i in range(s.num_agents):
                ax.plot(*ep.xy[t, i], marker="o", markersize=7, color="white",
                        markeredgecolor=colours[i], markeredgewidth=2.0)
            ax.annotate(f"t = {t * s.dt:.1f} s", ep.xy[t, 0], xytext=(6, 6),
                        textcoords="offset points", fontsize=8)
        shown_steps.update(steps)
        collision = ep.status == report.DEFAULT_STATUS_LABELS[STATUS_COLLISION]
        ax.set_title(f"{s.label}\n{end_text(s, ep)}; predictions at rows "
                     f"{', '.join(map(str, steps)) or 'none'}", fontsize=10,
                     color="red" if collision else "black")
        frame_axes(ax, xlim, ylim)
    for ax in axes[len(sets):]:
        ax.set_visible(False)
    s0 = sets[0]
    handles = report.trajectory_legend(colours, s0.num_agents,
                                       f"goal ({pf.goal_radius:g} m region)")
    handles += [
        Line2D([], [], linestyle="none", marker="o", color="white", markeredgecolor="grey",
               markeredgewidth=2.0, label="position at a chosen step t"),
        Line2D([], [], linestyle="--", marker=".", color="grey",
               label="prediction made at t (k = 1..H)"),
        Patch(facecolor=(0.5, 0.5, 0.5, 0.1), edgecolor=(0.3, 0.3, 0.3, 0.6),
              label=textwrap.fill(tightening_label(pf, s0), 34)),
    ]
    axes[ncols - 1].legend(handles=handles, loc="upper left", bbox_to_anchor=(1.03, 1.0),
                           fontsize=8, borderaxespad=0.0)
    fig.suptitle(f"Episode {index}: paths, predictions and CP tightening — "
                 f"{os.path.basename(pf.path)}")
    return fig


def shown_agents(s: EpisodeSet) -> List[int]:
    """Predicted agents whose radii some other agent plans with (all if none is)."""
    used = [j for j in range(s.num_agents)
            if any(s.uses_cp[i] for i in range(s.num_agents) if i != j)]
    return used or list(range(s.num_agents))


def figure_scores(pf: PlotFile, s: EpisodeSet) -> Figure:
    agents = shown_agents(s)
    fig = Figure(figsize=(max(8.0, 0.75 * s.horizon + 3.0), 3.9 * len(agents) + 0.8),
                 layout="constrained")
    axes = fig.subplots(len(agents), 1, squeeze=False).ravel()
    k = np.arange(1, s.horizon + 1)
    rng = np.random.default_rng(0)  # the jitter of the points only
    for ax, j in zip(axes, agents):
        u = s.scores[:, j, :]  # (E, H)
        applied = any(s.uses_cp[i] for i in range(s.num_agents) if i != j)
        ax.boxplot([u[:, c] for c in range(s.horizon)], positions=k, widths=0.55,
                   whis=(5, 95), showfliers=False, patch_artist=True,
                   boxprops=dict(facecolor=(0.6, 0.75, 0.9, 0.6)),
                   medianprops=dict(color="navy"))
        if s.num_episodes <= 2000:
            jitter = rng.uniform(-0.18, 0.18, u.shape)
            ax.plot((k[None, :] + jitter).ravel(), u.ravel(), linestyle="none", marker=".",
                    markersize=3, color="black", alpha=min(0.6, 30.0 / max(1, s.num_episodes)))
        q = s.q[j]
        finite = np.isfinite(q)
        ax.hlines(q[finite], k[finite] - 0.38, k[finite] + 0.38, color="red", linewidth=2.5,
                  label=f"q[{j},k] of the set" + ("" if applied else " (no agent plans with it)"))
        report.plot_series(ax, k, np.where(finite, np.nan, q), color="red")
        top = np.nanmax(np.concatenate([u.ravel(), q[finite], [0.0]]))
        ax.set_ylim(0.0, 1.18 * top if top > 0 else 1.0)
        for c, n in enumerate(scores_above_q(s, j)):
            ax.text(k[c], 1.0, f"{100.0 * n / max(1, s.num_episodes):.0f}%",
                    transform=ax.get_xaxis_transform(),
                    ha="center", va="bottom", fontsize=8, color="red")
        if pf.epsilon is not None:
            ax.text(1.0, 1.09, f"target ε = {100 * pf.epsilon:g} %", transform=ax.transAxes,
                    ha="right", va="bottom", fontsize=8, color="red")
        ax.set_xticks(k)
        ax.set_xlabel("prediction step k")
        ax.set_ylabel(f"score U[{j},k] [m]")
        ax.set_title(f"predicted agent {j}: boxes 25–75 %, whiskers 5–95 %, dots = episodes; "
                     f"red % = share with U > q", fontsize=9, pad=16)
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    fig.suptitle(f"Nonconformity scores $U_{{j,k}} = \\max_t \\|Y_{{t+k,j}} - "
                 f"\\hat Y_{{t+k|t,j}}\\|$ over {s.num_episodes} episodes — {s.label} — "
                 f"{os.path.basename(pf.path)}", fontsize=11)
    return fig


def scores_above_q(s: EpisodeSet, j: int) -> np.ndarray:
    """(H,) episodes with U[j,k] > q[j,k] (+ 1 nm, as the protocol counts misdetections)."""
    return (s.scores[:, j, :] > s.q[j][None, :] + MISDETECTION_TOLERANCE_M).sum(axis=0)


def outcome_counts(s: EpisodeSet):
    """(label, count, of) per outcome."""
    status = s.status
    rows = [
        ("success", s.success.sum(), s.num_episodes, "episodes"),
        ("collision", (status == STATUS_COLLISION).sum(), s.num_episodes, "episodes"),
        ("all at goal", (status == STATUS_ALL_AT_GOAL).sum(), s.num_episodes, "episodes"),
        ("timeout", (status == STATUS_TIMEOUT).sum(), s.num_episodes, "episodes"),
        ("non-finite state", (status == STATUS_NON_FINITE).sum(), s.num_episodes, "episodes"),
        ("ego at goal", s.reached_goal[:, 0].sum(), s.num_episodes, "episodes"),
        ("solver failures", s.solver_failures.sum(), s.solves.sum(), "solves"),
    ]
    if s.predictor_failures is not None:
        # One prediction per agent and decision row.
        rows.append(("predictor failures", s.predictor_failures.sum(),
                     int(s.decision_rows.sum()) * s.num_agents, "predictions"))
    return [(name, int(n), int(d)) for name, n, d, _ in rows]


def outcome_rates(s: EpisodeSet):
    """(label, percent, "count/of") per outcome."""
    return [(name, 100.0 * n / d if d > 0 else 0.0, f"{n}/{d}") for name, n, d in outcome_counts(s)]


def figure_outcomes(pf: PlotFile) -> Figure:
    names = [r[0] for r in outcome_rates(pf.sets[0])]
    fig = Figure(figsize=(min(18.0, 9.0 + 0.9 * len(pf.sets)), 6.2), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / len(pf.sets)
    x = np.arange(len(names))
    palette = matplotlib.colormaps["tab10"]
    for n, s in enumerate(pf.sets):
        rates = {r[0]: r for r in outcome_rates(s)}
        values = [rates[name][1] if name in rates else np.nan for name in names]
        pos = x - 0.4 + width * (n + 0.5)
        ax.bar(pos, values, width=width * 0.92, color=palette(n % 10),
               label=f"{s.label} ({s.num_episodes} episodes)")
        crowded = len(pf.sets) > 2  # labels upright would overlap: turn them
        for p, name, v in zip(pos, names, values):
            if name in rates:
                label = f"{v:.1f}% ({rates[name][2]})" if crowded else f"{v:.1f}%\n{rates[name][2]}"
                ax.text(p, v + 1.0, label, ha="center", va="bottom", fontsize=7 if crowded else 8,
                        rotation=90 if crowded else 0)
    ax.set_xticks(x)
    ax.set_xticklabels([n.replace(" ", "\n", 1) if len(n) > 10 else n for n in names])
    ax.set_ylim(0.0, 135.0 if len(pf.sets) > 2 else 118.0)
    ax.set_ylabel("rate [%]")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title("episodes: success (ego at goal, no collision) and end status; failures: "
                 "per solve and per prediction (labels: %, count)", fontsize=9)
    fig.suptitle(f"Outcome rates — {os.path.basename(pf.path)}")
    return fig


def animation_writer(choice: str):
    """(writer class name, extension) or (None, why not)."""
    from matplotlib import animation
    have_pillow = True
    try:
        import PIL  # noqa: F401
    except ImportError:
        have_pillow = False
    have_ffmpeg = shutil.which("ffmpeg") is not None
    if choice in ("auto", "gif") and have_pillow:
        return animation.PillowWriter, "gif"
    if choice in ("auto", "mp4") and have_ffmpeg:
        return animation.FFMpegWriter, "mp4"
    if choice == "gif":
        return None, "Pillow (python3-pil) is not importable"
    if choice == "mp4":
        return None, "ffmpeg is not on PATH"
    return None, "neither Pillow (python3-pil, for a GIF) nor ffmpeg on PATH (for an MP4) is present"


def write_animation(pf: PlotFile, index: int, out_dir: str, dpi: int, writer_cls, ext) -> str:
    from matplotlib import animation
    sets = [s for s in pf.sets if index in s.episodes]
    nrows, ncols = grid(len(sets))
    fig = Figure(figsize=(4.6 * ncols, 4.6 * nrows + 0.4), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[len(sets):]:
        ax.set_visible(False)
    xlim, ylim = report.trajectory_limits([s.episodes[index] for s in sets], pf.goal_radius)
    colours = agent_colours(sets[0].num_agents)
    rows = max(len(s.episodes[index].xy) for s in sets)
    stride = max(1, -(-rows // MAX_FRAMES))
    frames = list(range(0, rows, stride))
    if frames[-1] != rows - 1:
        frames.append(rows - 1)
    dt = sets[0].dt
    dynamic: List = []

    def draw(t):
        for a in dynamic:
            a.remove()
        dynamic.clear()
        for ax, s in zip(axes, sets):
            ep = s.episodes[index]
            tt = min(t, len(ep.xy) - 1)
            for i in range(s.num_agents):
                dynamic.extend(ax.plot(ep.xy[: tt + 1, i, 0], ep.xy[: tt + 1, i, 1],
                                       color=colours[i], linewidth=1.5))
                body = Circle(tuple(ep.xy[tt, i]), pf.collision_distance / 2.0,
                              facecolor=colours[i], edgecolor="black", alpha=0.9, zorder=5)
                ax.add_patch(body)
                dynamic.append(body)
            if tt < len(ep.xy) - 1:
                dynamic.extend(draw_predictions(ax, pf, s, ep, tt, colours))
            done = tt == len(ep.xy) - 1
            dynamic.append(ax.text(0.02, 0.97, f"t = {tt * s.dt:.1f} s" +
                                   (f"  ({end_text(s, ep)})" if done else ""),
                                   transform=ax.transAxes, va="top", fontsize=9,
                                   bbox=dict(facecolor="white", alpha=0.8, edgecolor="none")))
        return dynamic

    for ax, s in zip(axes, sets):
        ep = s.episodes[index]
        for i in range(s.num_agents):
            ax.plot(*ep.goal[i], marker="*", markersize=12, color=colours[i],
                    markeredgecolor="black")
            ax.add_patch(Circle(tuple(ep.goal[i]), pf.goal_radius, fill=False,
                                edgecolor=colours[i], linestyle="--"))
        ax.set_title(s.label, fontsize=10)
        frame_axes(ax, xlim, ylim)
    fig.suptitle(f"Episode {index} — discs: agents (collision diameter "
                 f"{pf.collision_distance:g} m); {tightening_label(pf, sets[0])}", fontsize=8)
    fps = max(1.0, min(25.0, 1.0 / (dt * stride)))
    anim = animation.FuncAnimation(fig, draw, frames=frames, blit=False)
    return report.write_atomically(out_dir, f"animation_ep{index}.{ext}",
                                   lambda tmp: anim.save(tmp, writer=writer_cls(fps=fps), dpi=dpi))


# ----------------------------------------------------------------------------- driver


def safe_name(set_name: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", set_name).strip("_")


def text(path: str) -> str:
    """A path for the JSON manifest: bytes that are not UTF-8 become U+FFFD."""
    return os.fsencode(path).decode("utf-8", errors="replace")


def plot(pf: PlotFile, args, out_dir: str) -> dict:
    os.makedirs(out_dir, exist_ok=True)
    manifest = {"file": text(pf.path), "kind": pf.kind, "out": text(out_dir), "figures": [],
                "skipped": []}
    warnings: List[str] = []

    def emit(path: str, figure: str, **extra):
        manifest["figures"].append({"figure": figure, "path": text(path), **extra})
        if not args.quiet:
            print(path, flush=True)

    def save(fig: Figure, name: str, figure: str, **extra):
        emit(report.save(fig, out_dir, name, dpi=args.dpi), figure, **extra)

    for index in pf.chosen:
        save(figure_trajectories(pf, index, args.steps, warnings),
             f"trajectories_ep{index}.png", "trajectories", episode=index)
    for s in pf.sets:
        name = "scores.png" if not s.name else f"scores_{safe_name(s.name)}.png"
        above = {str(j): [int(v) for v in scores_above_q(s, j)] for j in shown_agents(s)}
        save(figure_scores(pf, s), name, "scores", set=s.path, episodes=s.num_episodes,
             above_q=above)
    save(figure_outcomes(pf), "outcomes.png", "outcomes",
         sets=[{"set": s.path, "label": s.label,
                "counts": {name: [n, d] for name, n, d in outcome_counts(s)}} for s in pf.sets])
    if args.animation != "none":
        index = args.animate if args.animate is not None else pf.chosen[0]
        writer, ext = animation_writer(args.animation)
        if writer is None:
            reason = ext
            manifest["skipped"].append({"figure": "animation", "reason": reason})
            warnings.append(f"animation skipped: {reason}")
        else:
            emit(write_animation(pf, index, out_dir, min(args.dpi, 80), writer, ext),
                 "animation", episode=index)
    for w in warnings:
        print(f"{args.prog}: warning: {w}", file=sys.stderr)
    return manifest


def episode_range(text: str):
    m = re.fullmatch(r"(\d+):(\d*)", text)
    if not m or (m.group(2) and int(m.group(2)) <= int(m.group(1))):
        raise argparse.ArgumentTypeError(f"expected A:B (or A: for 'to the end') with "
                                         f"0 <= A < B, got '{text}'")
    return int(m.group(1)), int(m.group(2)) if m.group(2) else None


def step_list(text: str):
    if text == "auto":
        return None
    try:
        values = sorted({int(v) for v in text.split(",") if v.strip()})
    except ValueError:
        values = []
    if not values or values[0] < 0:
        raise argparse.ArgumentTypeError(f"expected 'auto' or comma-separated rows t >= 0, "
                                         f"got '{text}'")
    return values


def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog=PROG, description=__doc__.split("\n\n")[0],
        epilog=__doc__[__doc__.index("trajectories_ep"):__doc__.index("Run with")].rstrip(),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file", metavar="FILE.h5")
    parser.add_argument("--out", metavar="DIR", help="default: <FILE stem>_plots/ beside FILE")
    parser.add_argument("--episodes", dest="episode_range", type=episode_range, default=None,
                        metavar="A:B", help="episodes for the trajectory figures (the run's "
                        "episode numbers); default: the first two of the file")
    parser.add_argument("--steps", type=step_list, default=None, metavar="T[,T...]",
                        help="rows t whose predictions are drawn; default auto")
    parser.add_argument("--set", action="append", default=[], metavar="NAME",
                        help="run files: a set under /sets (repeatable), or 'all'")
    parser.add_argument("--animate", type=int, default=None, metavar="E",
                        help="episode of the animation (default: the first chosen)")
    parser.add_argument("--animation", choices=("auto", "gif", "mp4", "none"), default="auto")
    parser.add_argument("--dpi", type=int, default=report.DPI)
    parser.add_argument("--manifest", metavar="PATH",
                        help="also write what was drawn as JSON to PATH")
    parser.add_argument("--prog", default=PROG, help=argparse.SUPPRESS)
    parser.add_argument("--quiet", action="store_true", help="do not print the paths written")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        pf = load(args.file, args)
    except RunFileError as err:
        print(f"{args.prog}: error: {err}", file=sys.stderr)
        return 2
    except UsageError as err:
        print(f"{args.prog}: error: {err}", file=sys.stderr)
        return 2
    except RunDataError as err:
        print(f"{args.prog}: error: {args.file}: {err}", file=sys.stderr)
        return 1
    except (OSError, KeyError, ValueError) as err:  # h5py's errors for damaged data
        print(f"{args.prog}: error: {args.file}: cannot read: {err}", file=sys.stderr)
        return 1
    out_dir = args.out
    if out_dir is None:
        stem = os.path.splitext(os.path.basename(args.file))[0]
        out_dir = os.path.join(os.path.dirname(os.path.abspath(args.file)), f"{stem}_plots")
    manifest = plot(pf, args, out_dir)
    if args.manifest:
        fd, tmp = tempfile.mkstemp(prefix=os.path.basename(args.manifest) + ".tmp-",
                                   dir=os.path.dirname(os.path.abspath(args.manifest)))
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            json.dump(manifest, out, default=str)
        os.replace(tmp, args.manifest)
    return 0


if __name__ == "__main__":
    sys.exit(main())
