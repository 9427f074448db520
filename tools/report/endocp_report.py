#!/usr/bin/python3
"""Figures for one `endocp reproduce` run file (HDF5, format "endocp-run", version 1).

Reads RUN.h5 and writes PNG figures into an output directory (default: `<RUN stem>_report/`
next to the run file). Methods are taken from /methods (in the order ncp, bcp, icp, iscp,
aci; aci, the online baseline beyond the paper, is labelled "ACI\u2020");
a method listed in the root attribute `methods` must be present. Figures:

q_<m>.png                 (m = bcp, icp, iscp, when present) the radii q^(r)_{j,k} [m] over
                          the horizon k = 1..H, one line per row r (colour gradient from
                          early to late r), one subplot per calibrated agent j (root attribute
                          `calibrated_agents`), as the paper's "q^(r) over H" figures. Rows
                          that are all zero (row 0) are left out; +inf entries are drawn as
                          triangles at the top edge and listed in the subplot title.
convergence.png           ICP and ISCP over the iterations r: Delta q (log scale, dashed line
                          at the stopping threshold phi, ring at stop_iteration), the W1 norm
                          of the score-distribution shift between consecutive calibration
                          sets, and the contraction ratio Delta q^(r) / Delta q^(r-1) with a
                          line at 1 (< 1: contracting).
metrics_<m>.png           (m = icp, iscp) test metrics over r: collision, success and
                          misdetection (all steps) [%] with a line at 100*epsilon, and ego /
                          other deviation [m] with the mean navigation time [s] on a twin axis.
misdetection_steps_<m>.png (m = icp, iscp) misdetection [%] per prediction step k, one line
                          per row r, with a line at 100*epsilon.
trajectories_ep<e>.png    for each requested test episode e (--episodes, default 0,1): one
                          subplot per method with the x-y path of every agent in the method's
                          final test set (methods/<m>/test_set[final_iteration]), start and
                          goal markers, the goal region (radius 0.3 m), the end position, and
                          a note and red crosses when the episode ended in a collision; equal
                          aspect and the same axis limits in every subplot (paper Figure 2).

q_icp_gamma_<g>.png       (the gamma study, configs/paper-3agent-gamma.toml: methods listed in
                          the root attribute `gamma_study`) q^(r) over the horizon, as q_<m>.png.
gamma_study.png           the gamma study over the iterations r, one colour per gamma: Delta q
                          (log, line at phi, ring at the stop), misdetection (all steps) with
                          a line at 100*epsilon, q^(r)_{j,H} (the last step's radius, one line
                          style per agent j) and collision [%].
case_deadlock_ep<e>.png   the paper's Fig. 2 cases, found in BCP's final test set: a deadlock
case_deviation_ep<e>.png  (the ego ends neither at its goal nor in a collision, and is the
                          farthest from its goal of all such episodes) and a large deviation
                          (the largest maximum distance of the ego's path from the straight
                          line start-goal); drawn as trajectories_ep<e>.png for BCP, ICP and
                          ISCP on the same test episode e. Ties go to the lowest e; a case
                          with no candidate is left out with a warning.

A multi-seed run file (`reproduce --seeds`, root attribute `layout` = "seeds") gets instead:

seeds_headline.png        collision, misdetection and success [%] per method: the mean over
                          the seeds with its 95 % Student-t interval (/summary/comparison) as
                          a bar with an error bar, and each seed's value (its final row) as a
                          dot; a line at 100*epsilon on the misdetection panel.
seeds_stop_iteration.png  (ICP, ISCP) how many seeds stopped at each iteration r
                          (/summary/methods/<m>/stop_iteration; "never" for -1).

Exit status: 0 on success; 2 if the run file is missing, unreadable or not an endocp-run
file (root attribute `format`); 1 if a dataset, group or attribute the figures need is
missing or has an unexpected shape (the message names it).

Run with Debian's /usr/bin/python3 (python3-h5py, python3-numpy, python3-matplotlib).
"""

import argparse
import dataclasses
import os
import re
import sys
import tempfile
from typing import Dict, List, Optional

import h5py
import numpy as np
import matplotlib

matplotlib.use("Agg")
from matplotlib.figure import Figure  # noqa: E402  (after choosing the backend)
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

RUN_FORMAT = "endocp-run"
RUN_FORMAT_VERSION = 3
METHOD_ORDER = ("ncp", "bcp", "icp", "iscp", "aci")
ITERATIVE_METHODS = ("icp", "iscp")
Q_FIGURE_METHODS = ("bcp", "icp", "iscp")
METHOD_LABELS = {"ncp": "NCP", "bcp": "BCP", "icp": "ICP", "iscp": "ISCP",
                 "aci": "ACI\u2020"}  # the dagger: not in the paper
STATUS_COLLISION = 1
DEFAULT_STATUS_LABELS = {0: "all_at_goal", 1: "collision", 2: "timeout", 3: "non_finite_state"}
METRIC_NAMES = ("collision", "success", "misdetection", "misdetection_step", "ego_deviation",
                "other_deviation", "nav_time")
DPI = 120
GAMMA_STUDY_PREFIX = "icp_gamma_"
CASE_METHODS = ("bcp", "icp", "iscp")  # Fig. 2: BCP's case beside the same scenario


class RunFileError(Exception):
    """The file is missing, unreadable or not an endocp run file (exit status 2)."""


class RunDataError(Exception):
    """A required dataset, group or attribute is missing or malformed (exit status 1)."""


# ----------------------------------------------------------------------------- reading


def as_text(value) -> str:
    """A string attribute or dataset element (fixed-length bytes or str) as str."""
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value[()]
    if isinstance(value, (bytes, np.bytes_)):
        return value.decode("utf-8", errors="replace").rstrip("\0")
    return str(value)


def require_attr(obj, name: str):
    if name not in obj.attrs:
        where = "root" if obj.name == "/" else f"'{obj.name}'"
        raise RunDataError(f"required attribute '{name}' of {where} is missing")
    return obj.attrs[name]


def require_group(f: h5py.File, path: str, why: str = "") -> h5py.Group:
    node = f.get(path)
    if not isinstance(node, h5py.Group):
        raise RunDataError(f"required group '{path}' is missing{why}")
    return node


def require_dataset(f: h5py.File, path: str, shape: Optional[tuple] = None) -> np.ndarray:
    """Read a whole dataset; `shape` may hold None for axes of any length."""
    node = f.get(path)
    if not isinstance(node, h5py.Dataset):
        raise RunDataError(f"required dataset '{path}' is missing")
    if shape is not None:
        ok = len(node.shape) == len(shape) and all(
            want is None or want == got for want, got in zip(shape, node.shape))
        if not ok:
            want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
            raise RunDataError(f"dataset '{path}' has shape {node.shape}, expected {want}")
    return node[()]


@dataclasses.dataclass
class Episode:
    """One test episode of one method's final test set."""
    xy: np.ndarray          # (T+1, N, 2) positions [m]
    start: np.ndarray       # (N, 2)
    goal: np.ndarray        # (N, 2)
    collided: np.ndarray    # (N,) 0/1
    status: str
    duration_s: float       # T * dt, NaN if dt is unknown


@dataclasses.dataclass
class Method:
    name: str
    gamma: float
    iterations: int         # R, the last row index
    stop_iteration: int     # -1 if never
    final_iteration: int
    q: np.ndarray           # (R+1, N, H)
    test_set: List[str]     # (R+1) set paths
    delta_q: Optional[np.ndarray] = None      # (R+1)   iterative methods only
    w1_norm: Optional[np.ndarray] = None      # (R+1)
    contraction: Optional[np.ndarray] = None  # (R+1)
    metrics: Dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    episodes: Dict[int, Episode] = dataclasses.field(default_factory=dict)

    @property
    def label(self) -> str:
        if self.name.startswith(GAMMA_STUDY_PREFIX):
            return f"ICP (γ study, γ = {self.gamma:g})"
        return METHOD_LABELS.get(self.name, self.name.upper())


@dataclasses.dataclass
class Run:
    path: str
    setup: str
    num_agents: int
    horizon: int
    epsilon: float
    phi: float
    calibrated_agents: List[int]
    collision_unit: str
    methods: Dict[str, Method]  # in METHOD_ORDER
    study: List[Method] = dataclasses.field(default_factory=list)  # the gamma study's runs
    cases: Dict[str, int] = dataclasses.field(default_factory=dict)  # Fig. 2 case -> episode
    goal_radius: Optional[float] = None  # [m], from the stored configuration


def config_values(f: h5py.File) -> dict:
    """The keys of the stored configuration (root attribute `config`, TOML), any table."""
    if "config" not in f.attrs:
        return {}
    text = as_text(f.attrs["config"])
    try:
        import tomllib
        tables = tomllib.loads(text)
        return {k: v for t in tables.values() if isinstance(t, dict) for k, v in t.items()}
    except Exception:  # no tomllib (Python < 3.11) or a config that is not TOML: read lines
        out = {}
        for m in re.finditer(r"^([a-z-]+)\s*=\s*([-+0-9.eE]+)\s*$", text, re.MULTILINE):
            try:
                out[m.group(1)] = float(m.group(2))
            except ValueError:
                pass
        return out


def goal_radius(cfg: dict) -> Optional[float]:
    """The run's goal region [m] from its stored configuration (the engine's setting, one
    home: docs/simulation.md), or None for a file without one (nothing is drawn then)."""
    value = cfg.get("goal-radius")
    return float(value) if isinstance(value, (int, float)) else None


def open_run(path: str) -> h5py.File:
    if not os.path.exists(path):
        raise RunFileError(f"{path}: no such file")
    if not os.path.isfile(path):
        raise RunFileError(f"{path}: not a regular file")
    try:
        f = h5py.File(path, "r")
    except OSError as err:
        raise RunFileError(f"{path}: cannot open as HDF5 ({err})") from None
    fmt = as_text(f.attrs["format"]) if "format" in f.attrs else None
    if fmt != RUN_FORMAT:
        f.close()
        found = "missing" if fmt is None else f"'{fmt}'"
        raise RunFileError(f"{path}: not an endocp run file (root attribute 'format' is {found}, "
                           f"expected '{RUN_FORMAT}')")
    version = f.attrs.get("format_version")
    if version is not None and int(version) != RUN_FORMAT_VERSION:
        f.close()
        raise RunFileError(f"{path}: unsupported format_version {int(version)} "
                           f"(this tool reads version {RUN_FORMAT_VERSION})")
    return f


def read_episode(f: h5py.File, set_path: str, e: int, num_agents: int) -> Optional[Episode]:
    """Episode e of the set at set_path, or None if the set has fewer episodes."""
    offsets = require_dataset(f, f"{set_path}/episode_offset", (None,))
    if e >= len(offsets) - 1:
        return None
    begin, end = int(offsets[e]), int(offsets[e + 1])
    state = f.get(f"{set_path}/state")
    if not isinstance(state, h5py.Dataset):
        raise RunDataError(f"required dataset '{set_path}/state' is missing")
    if state.ndim != 3 or state.shape[1] != num_agents or state.shape[2] < 2:
        raise RunDataError(f"dataset '{set_path}/state' has shape {state.shape}, "
                           f"expected (any, {num_agents}, 4)")
    xy = state[begin:end, :, 0:2]
    status_ds = f.get(f"{set_path}/status")
    if not isinstance(status_ds, h5py.Dataset):
        raise RunDataError(f"required dataset '{set_path}/status' is missing")
    labels = dict(DEFAULT_STATUS_LABELS)
    enum = h5py.check_enum_dtype(status_ds.dtype)
    if enum:
        labels.update({int(v): k for k, v in enum.items()})
    status = int(status_ds[e])
    start = require_dataset(f, f"{set_path}/start", (None, num_agents, 2))[e]
    goal = require_dataset(f, f"{set_path}/goal", (None, num_agents, 2))[e]
    collided = require_dataset(f, f"{set_path}/collided", (None, num_agents))[e]
    dt = f[set_path].attrs.get("dt")
    duration = (end - begin - 1) * float(dt) if dt is not None else float("nan")
    return Episode(xy=xy, start=start, goal=goal, collided=collided,
                   status=labels.get(status, f"status {status}"), duration_s=duration)


def read_method(f: h5py.File, name: str, run_shape: tuple, episodes: List[int]) -> Method:
    num_agents, horizon = run_shape
    base = f"/methods/{name}"
    g = require_group(f, base)
    rows = int(require_attr(g, "iterations")) + 1
    method = Method(
        name=name,
        gamma=float(g.attrs.get("gamma", np.nan)),
        iterations=rows - 1,
        stop_iteration=int(require_attr(g, "stop_iteration")),
        final_iteration=int(require_attr(g, "final_iteration")),
        q=require_dataset(f, f"{base}/q", (rows, num_agents, horizon)).astype(float),
        test_set=[as_text(s) for s in require_dataset(f, f"{base}/test_set", (rows,))],
    )
    if not 0 <= method.final_iteration < rows:
        raise RunDataError(f"attribute 'final_iteration' of '{base}' is "
                           f"{method.final_iteration}, outside the rows 0..{rows - 1}")
    if name in ITERATIVE_METHODS or name.startswith(GAMMA_STUDY_PREFIX):
        method.delta_q = require_dataset(f, f"{base}/delta_q", (rows,)).astype(float)
        method.w1_norm = require_dataset(f, f"{base}/w1_norm", (rows,)).astype(float)
        method.contraction = require_dataset(f, f"{base}/contraction", (rows,)).astype(float)
        for metric in METRIC_NAMES:
            shape = (rows, horizon) if metric == "misdetection_step" else (rows,)
            method.metrics[metric] = require_dataset(
                f, f"{base}/metrics/{metric}", shape).astype(float)
    set_path = method.test_set[method.final_iteration]
    require_group(f, set_path, f" ({base}/test_set[{method.final_iteration}])")
    for e in episodes:
        episode = read_episode(f, set_path, e, num_agents)
        if episode is not None:
            method.episodes[e] = episode
    return method


def ego_deviation_max(xy: np.ndarray, start: np.ndarray, goal: np.ndarray) -> float:
    """Largest distance [m] of the ego's path (T, 2) from the straight line start-goal."""
    d = goal - start
    length = float(np.hypot(*d))
    rel = xy[np.isfinite(xy).all(axis=1)] - start
    if length == 0 or not len(rel):
        return float(np.hypot(*rel.T).max()) if len(rel) else float("nan")
    return float(np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]).max() / length)


def find_cases(f: h5py.File, set_path: str, num_agents: int,
               region_m: Optional[float]) -> Dict[str, int]:
    """The Fig. 2 cases among the test set's episodes (module docstring): case -> episode."""
    offsets = require_dataset(f, f"{set_path}/episode_offset", (None,))
    state = f[f"{set_path}/state"]
    start = require_dataset(f, f"{set_path}/start", (None, num_agents, 2))
    goal = require_dataset(f, f"{set_path}/goal", (None, num_agents, 2))
    collided = require_dataset(f, f"{set_path}/collided", (None, num_agents))
    best = {"deadlock": (-np.inf, -1), "deviation": (-np.inf, -1)}
    for e in range(len(offsets) - 1):
        xy = state[int(offsets[e]):int(offsets[e + 1]), 0, 0:2]
        finite = xy[np.isfinite(xy).all(axis=1)]
        if not len(finite):
            continue
        dev = ego_deviation_max(xy, start[e, 0], goal[e, 0])
        if dev > best["deviation"][0]:
            best["deviation"] = (dev, e)
        miss = float(np.hypot(*(finite[-1] - goal[e, 0])))
        if not collided[e].any() and miss > (region_m or 0.0) and miss > best["deadlock"][0]:
            best["deadlock"] = (miss, e)
    return {case: e for case, (_, e) in best.items() if e >= 0}


def load_run(path: str, episodes: List[int]) -> Run:
    """Read everything the figures need, so that errors come before any PNG is written."""
    with open_run(path) as f:
        num_agents = int(require_attr(f, "num_agents"))
        horizon = int(require_attr(f, "horizon"))
        calibrated = [int(j) for j in np.atleast_1d(require_attr(f, "calibrated_agents"))]
        bad = [j for j in calibrated if not 0 <= j < num_agents]
        if bad:
            raise RunDataError(f"root attribute 'calibrated_agents' holds {bad}, "
                               f"not agents of 0..{num_agents - 1}")
        groups = require_group(f, "/methods")
        listed = [m.strip() for m in as_text(f.attrs.get("methods", "")).split(",") if m.strip()]
        for m in listed:
            if m in METHOD_ORDER:
                require_group(f, f"/methods/{m}", " (listed in root attribute 'methods')")
        present = [m for m in METHOD_ORDER if m in groups]
        if not present:
            raise RunDataError("required group '/methods/<m>' is missing for every method "
                               f"({', '.join(METHOD_ORDER)})")
        study = [m.strip() for m in as_text(f.attrs.get("gamma_study", "")).split(",") if m.strip()]
        for m in study:
            require_group(f, f"/methods/{m}", " (listed in root attribute 'gamma_study')")
        cases = {}
        if "bcp" in present:
            final = int(require_attr(f["/methods/bcp"], "final_iteration"))
            bcp_test = as_text(require_dataset(f, "/methods/bcp/test_set")[final])
            cases = find_cases(f, bcp_test, num_agents, goal_radius(config_values(f)))
        wanted = sorted(set(episodes) | set(cases.values()))
        return Run(
            path=path,
            setup=as_text(f.attrs.get("setup", "")),
            num_agents=num_agents,
            horizon=horizon,
            epsilon=float(require_attr(f, "epsilon")),
            phi=float(require_attr(f, "phi")),
            calibrated_agents=calibrated,
            collision_unit=as_text(f.attrs.get("collision_unit", "episode")),
            methods={m: read_method(f, m, (num_agents, horizon), wanted) for m in present},
            study=[read_method(f, m, (num_agents, horizon), []) for m in study],
            cases=cases,
            goal_radius=goal_radius(config_values(f)),
        )


# ----------------------------------------------------------------------------- helpers


def row_colours(rows: int, cmap_name: str = "viridis"):
    """Colours for rows 0..rows-1, from dark (early) to light (late)."""
    cmap = matplotlib.colormaps[cmap_name]
    return [cmap(0.05 + 0.85 * r / max(1, rows - 1)) for r in range(rows)]


def row_label(method: Method, r: int) -> str:
    tags = []
    if r == method.stop_iteration:
        tags.append("stop")
    if r == method.final_iteration:
        tags.append("final")
    return f"r = {r}" + (f" ({', '.join(tags)})" if tags else "")


def integer_iterations(ax, rows: int):
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlim(-0.4, max(rows - 1, 1) + 0.4)


def plot_series(ax, x, y, **style):
    """Plot the finite points of y; draw +inf as triangles at the top edge of the axes.

    Returns the x positions of +inf values. Call after the finite data of the axes are in
    place (the triangles sit at a fixed fraction of the axes height)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    finite = np.isfinite(y)
    ax.plot(np.where(finite, x, np.nan), np.where(finite, y, np.nan), **style)
    pos_inf = x[np.isposinf(y)]
    if pos_inf.size:
        ax.plot(pos_inf, np.full(pos_inf.size, 0.97), linestyle="none", marker="^",
                markersize=9, color=style.get("color"), markeredgecolor="black",
                transform=ax.get_xaxis_transform(), clip_on=False)
    return pos_inf


def make_room_for_inf(ax):
    """Raise the top of the y axis so the +inf triangles sit above the finite data."""
    lo, hi = ax.get_ylim()
    if ax.get_yscale() == "log":
        ax.set_ylim(lo, hi * 4.0)
    else:
        ax.set_ylim(lo, hi + 0.2 * (hi - lo))


def inf_legend_handle():
    return Line2D([], [], linestyle="none", marker="^", markersize=9, color="grey",
                  markeredgecolor="black", label="+inf (drawn at the top edge)")


def write_atomically(out_dir: str, name: str, write) -> str:
    """Call write(tmp) for a temporary path beside out_dir/name, then rename it to that name,
    so a failure never leaves a partial file under the final name. Returns the final path."""
    path = os.path.join(out_dir, name)
    stem, ext = os.path.splitext(name)
    # An unpredictable name, created exclusively (mkstemp: O_CREAT | O_EXCL), so that a link
    # planted under a guessable name is never written through.
    fd, tmp = tempfile.mkstemp(prefix=f".{stem}.tmp-{os.getpid()}-", suffix=ext, dir=out_dir)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def save(fig: Figure, out_dir: str, name: str, dpi: int = DPI) -> str:
    """Write fig as out_dir/name (PNG), atomically (write_atomically)."""
    return write_atomically(out_dir, name, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))


def trajectory_legend(colours, num_agents: int, goal_label: str) -> list:
    """The legend entries every trajectory figure shares: one line per agent, the start,
    the goal (labelled goal_label), the end position and the collision mark."""
    handles = [Line2D([], [], color=colours[i], linewidth=2.0,
                      label=f"agent {i}" + (" (ego)" if i == 0 else ""))
               for i in range(num_agents)]
    return handles + [
        Line2D([], [], linestyle="none", marker="o", color="grey", markeredgecolor="black",
               label="start"),
        Line2D([], [], linestyle="none", marker="*", markersize=12, color="grey",
               markeredgecolor="black", label=goal_label),
        Line2D([], [], linestyle="none", marker="s", color="grey", markeredgecolor="black",
               label="end position"),
        Line2D([], [], linestyle="none", marker="X", markersize=12, color="red",
               markeredgecolor="black", label="collided agent"),
    ]


def run_title(run: Run) -> str:
    return f"{os.path.basename(run.path)}" + (f" ({run.setup})" if run.setup else "")


# ----------------------------------------------------------------------------- figures


def figure_q(run: Run, method: Method) -> Figure:
    """q^(r)_{j,k} over the horizon, one line per non-zero row, one subplot per agent j."""
    agents = run.calibrated_agents
    fig = Figure(figsize=(5.6 * len(agents) + 1.0, 4.6), layout="constrained")
    axes = fig.subplots(1, len(agents), squeeze=False)[0]
    k = np.arange(1, run.horizon + 1)
    colours = row_colours(method.iterations + 1)
    for ax, j in zip(axes, agents):
        rows = [r for r in range(method.iterations + 1) if not np.all(method.q[r, j] == 0)]
        finite = method.q[rows, j][np.isfinite(method.q[rows, j])] if rows else np.array([])
        top = 1.2 * finite.max() if finite.size and finite.max() > 0 else 1.0
        ax.set_ylim(0.0, top)
        inf_notes = []
        for r in rows:
            pos_inf = plot_series(ax, k, method.q[r, j], color=colours[r], marker="o",
                                  markersize=3.5, linewidth=1.8, label=row_label(method, r))
            inf_notes += [f"r={r}, k={int(kk)}" for kk in pos_inf]
        nan_rows = [r for r in rows if np.isnan(method.q[r, j]).any()]
        title = f"agent j = {j}"
        if inf_notes:
            title += f"\nq = +inf at {'; '.join(inf_notes)}"
        if nan_rows:
            title += f"\nNaN in rows {nan_rows} (gaps)"
        ax.set_title(title, color="firebrick" if inf_notes or nan_rows else "black",
                     fontsize=10)
        if not rows:
            ax.text(0.5, 0.5, "every row is zero", ha="center", va="center",
                    transform=ax.transAxes)
        ax.set_xlabel("prediction step k (k·Δt ahead)")
        ax.set_ylabel(r"$q^{(r)}_{j,k}$ [m]")
        ax.set_xticks(k)
        ax.grid(True, alpha=0.3)
        handles, _ = ax.get_legend_handles_labels()
        if inf_notes:
            handles.append(inf_legend_handle())
        if handles:
            ax.legend(handles=handles, fontsize=8, title=r"row r (policy $\pi(q^{(r)})$)",
                      title_fontsize=8, loc="upper left")
    gamma = f", γ = {method.gamma:g}" if np.isfinite(method.gamma) else ""
    fig.suptitle(f"{method.label}: CP radii $q^{{(r)}}$ over the horizon H = {run.horizon}"
                 f"{gamma} — {run_title(run)}")
    return fig


def figure_convergence(run: Run, methods: List[Method]) -> Figure:
    """Delta q (log), W1 norm and contraction ratio over the iterations."""
    fig = Figure(figsize=(8.0, 10.0), layout="constrained")
    ax_dq, ax_w1, ax_c = fig.subplots(3, 1, sharex=True)
    colours = {"icp": "tab:blue", "iscp": "tab:orange"}
    rows = max(m.iterations + 1 for m in methods)
    any_inf = {ax_dq: False, ax_w1: False, ax_c: False}
    any_finite = {ax_dq: False, ax_w1: False, ax_c: False}
    for m in methods:
        r = np.arange(m.iterations + 1)
        colour = colours.get(m.name, None)
        dq = np.where(m.delta_q > 0, m.delta_q, np.nan)  # log axis: drop Delta q <= 0
        any_inf[ax_dq] |= plot_series(ax_dq, r, dq, color=colour, marker="o",
                                      label=m.label).size > 0
        if 0 <= m.stop_iteration <= m.iterations and np.isfinite(dq[m.stop_iteration]):
            ax_dq.plot([m.stop_iteration], [dq[m.stop_iteration]], linestyle="none",
                       marker="o", markersize=14, markerfacecolor="none", markeredgecolor=colour,
                       label=f"{m.label} stop (r = {m.stop_iteration})")
        any_inf[ax_w1] |= plot_series(ax_w1, r, m.w1_norm, color=colour, marker="s",
                                      label=m.label).size > 0
        any_inf[ax_c] |= plot_series(ax_c, r, m.contraction, color=colour, marker="D",
                                     label=m.label).size > 0
        for ax, y in ((ax_dq, dq), (ax_w1, m.w1_norm), (ax_c, m.contraction)):
            any_finite[ax] |= bool(np.isfinite(y).any())
    ax_dq.axhline(run.phi, color="black", linestyle="--", linewidth=1.2,
                  label=f"stopping threshold φ = {run.phi:g}")
    ax_dq.set_yscale("log")
    ax_dq.set_ylabel("Δq [m]  (log scale)")
    ax_dq.set_title(r"$\Delta q = \max_j \|\hat q^{(r)}_j - q^{(r-1)}_j\|_2$ (Algorithm 1);"
                    r" stop when $\Delta q \leq \phi$", fontsize=10)
    ax_w1.set_ylabel(r"$\|W_1\|_2$ [m]")
    ax_w1.set_title(r"score-distribution shift $\max_j \|W_1(D^{(r)}_{cal}, "
                    r"D^{(r-1)}_{cal})_j\|_2$ (L2 over steps k)", fontsize=10)
    ax_c.axhline(1.0, color="black", linestyle="--", linewidth=1.2, label="ratio = 1")
    ax_c.set_ylabel(r"$\Delta q^{(r)} / \Delta q^{(r-1)}$  [–]")
    ax_c.set_title(r"contraction ratio (estimate of $L_{MPC} L_{CP}$; < 1: contracting)",
                   fontsize=10)
    ax_c.set_xlabel("iteration r")
    integer_iterations(ax_c, rows)
    for ax in (ax_dq, ax_w1, ax_c):
        ax.grid(True, which="both", alpha=0.3)
        handles, _ = ax.get_legend_handles_labels()
        if any_inf[ax]:
            handles.append(inf_legend_handle())
            make_room_for_inf(ax)
        ax.legend(handles=handles, fontsize=8, loc="best")
        if not any_finite[ax]:
            ax.text(0.5, 0.5, "no finite values", ha="center", va="center",
                    transform=ax.transAxes)
    fig.suptitle(f"Convergence of ICP / ISCP — {run_title(run)}")
    return fig


def figure_metrics(run: Run, method: Method) -> Figure:
    """Test metrics over the iterations: rates [%] and deviations [m] / nav time [s]."""
    fig = Figure(figsize=(13.0, 5.6), layout="constrained")
    ax_pct, ax_dev = fig.subplots(1, 2)
    r = np.arange(method.iterations + 1)
    mt = method.metrics
    unit = "agent-episodes" if run.collision_unit == "agent-episode" else "episodes"
    plot_series(ax_pct, r, mt["collision"], color="tab:red", marker="o",
                label=f"collision (% of {unit})")
    plot_series(ax_pct, r, mt["success"], color="tab:green", marker="s",
                label="success (% of episodes)")
    plot_series(ax_pct, r, mt["misdetection"], color="tab:purple", marker="D",
                label="misdetection, all steps (%)")
    ax_pct.axhline(100.0 * run.epsilon, color="tab:purple", linestyle="--", linewidth=1.2,
                   label=f"100·ε = {100.0 * run.epsilon:g} % (target misdetection)")
    ax_pct.set_ylim(-3.0, 103.0)
    ax_pct.set_ylabel("rate [%]")
    ax_pct.set_title("collision, success and misdetection on the test set of row r",
                     fontsize=10)

    plot_series(ax_dev, r, mt["ego_deviation"], color="tab:blue", marker="o",
                label="ego deviation [m]")
    plot_series(ax_dev, r, mt["other_deviation"], color="tab:cyan", marker="s",
                label="other-agent deviation [m]")
    ax_dev.set_ylabel("mean deviation from reference path [m]")
    ax_dev.set_ylim(bottom=0.0)
    ax_time = ax_dev.twinx()
    plot_series(ax_time, r, mt["nav_time"], color="tab:brown", marker="^", linestyle="-.",
                label="nav time [s] (right axis)")
    ax_time.set_ylabel("mean nav time (CP agents, successful episodes) [s]")
    ax_dev.set_title("path deviation and navigation time", fontsize=10)

    for ax in (ax_pct, ax_dev):
        ax.axvline(method.final_iteration, color="grey", linestyle=":", linewidth=1.2,
                   label=f"final iteration r = {method.final_iteration}")
        ax.set_xlabel(r"iteration r (policy $\pi(q^{(r)})$)")
        integer_iterations(ax, method.iterations + 1)
        ax.grid(True, alpha=0.3)
    below = dict(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3)
    ax_pct.legend(**below)
    handles = ax_dev.get_legend_handles_labels()[0] + ax_time.get_legend_handles_labels()[0]
    ax_dev.legend(handles=handles, **below)
    nan_note = ("  (misdetection is not defined at rows with q = 0)"
                if np.isnan(mt["misdetection"]).any() else "")
    fig.suptitle(f"{method.label}: test metrics over iterations — {run_title(run)}{nan_note}")
    return fig


def figure_misdetection_steps(run: Run, method: Method) -> Figure:
    """Per-step misdetection [%] over k, one line per row r."""
    fig = Figure(figsize=(8.0, 5.0), layout="constrained")
    ax = fig.subplots()
    k = np.arange(1, run.horizon + 1)
    steps = method.metrics["misdetection_step"]
    overall = method.metrics["misdetection"]
    colours = row_colours(method.iterations + 1)
    rows = [r for r in range(method.iterations + 1) if np.isfinite(steps[r]).any()]
    for r in rows:
        note = f", all steps {overall[r]:.2f} %" if np.isfinite(overall[r]) else ""
        plot_series(ax, k, steps[r], color=colours[r], marker="o", markersize=4,
                    label=row_label(method, r) + note)
    ax.axhline(100.0 * run.epsilon, color="black", linestyle="--", linewidth=1.2,
               label=f"100·ε = {100.0 * run.epsilon:g} %")
    if not rows:
        ax.text(0.5, 0.5, "no finite per-step misdetection", ha="center", va="center",
                transform=ax.transAxes)
    ax.set_xticks(k)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("prediction step k")
    ax.set_ylabel(r"misdetection [%] (scores $> q^{(r)}_{j,k}$)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(f"{method.label}: misdetection per prediction step on the test set of row r\n"
                 f"{run_title(run)}", fontsize=11)
    return fig


def trajectory_limits(episodes: List[Episode], goal: Optional[float]):
    """Common square x/y limits around every path, start, goal and goal region."""
    pts = [np.concatenate([ep.xy.reshape(-1, 2), ep.start, ep.goal]) for ep in episodes]
    pts = np.concatenate(pts)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if pts.size == 0:
        return (-1.0, 1.0), (-1.0, 1.0)
    lo, hi = pts.min(axis=0) - (goal or 0.0) - 0.4, pts.max(axis=0) + (goal or 0.0) + 0.4
    centre, half = (lo + hi) / 2.0, max(hi - lo) / 2.0
    return (centre[0] - half, centre[0] + half), (centre[1] - half, centre[1] + half)


def figure_trajectories(run: Run, e: int, methods: List[Method], what: str = "") -> Figure:
    """x-y paths of test episode e in each method's final test set (paper Figure 2)."""
    ncols = 2 if len(methods) == 4 else min(len(methods), 3)
    nrows = -(-len(methods) // ncols)
    fig = Figure(figsize=(4.4 * ncols + 2.4, 4.4 * nrows + 0.6), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    xlim, ylim = trajectory_limits([m.episodes[e] for m in methods], run.goal_radius)
    agent_colours = [matplotlib.colormaps["tab10"](i % 10) for i in range(run.num_agents)]
    for ax, m in zip(axes, methods):
        ep = m.episodes[e]
        for i in range(run.num_agents):
            c = agent_colours[i]
            ax.plot(ep.xy[:, i, 0], ep.xy[:, i, 1], color=c, linewidth=2.0)
            ax.plot(*ep.start[i], marker="o", markersize=8, color=c, markeredgecolor="black")
            ax.plot(*ep.goal[i], marker="*", markersize=12, color=c, markeredgecolor="black")
            if run.goal_radius is not None:
                ax.add_patch(Circle(tuple(ep.goal[i]), run.goal_radius, fill=False, edgecolor=c,
                                    linestyle="--", linewidth=1.2))
            last = ep.xy[np.isfinite(ep.xy[:, i]).all(axis=1), i]
            if len(last):
                ax.plot(*last[-1], marker="s", markersize=6, color=c, markeredgecolor="black")
                if ep.collided[i]:
                    ax.plot(*last[-1], marker="X", markersize=15, color="red",
                            markeredgecolor="black")
        collision = ep.status == DEFAULT_STATUS_LABELS[STATUS_COLLISION]
        when = f"{ep.duration_s:.1f} s" if np.isfinite(ep.duration_s) else ""
        if collision:
            end = "COLLISION" + (f" at {when}" if when else "")
        else:
            end = f"end: {ep.status}" + (f", {when}" if when else "")
        ax.set_title(f"{m.label} (r = {m.final_iteration})\n{end}",
                     fontsize=10, color="red" if collision else "black",
                     fontweight="bold" if collision else "normal")
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(True, alpha=0.3)
    handles = trajectory_legend(agent_colours, run.num_agents,
                                "goal" if run.goal_radius is None
                                else f"goal (dashed: {run.goal_radius:g} m region)")
    axes[ncols - 1].legend(handles=handles, loc="upper left", bbox_to_anchor=(1.04, 1.0),
                           fontsize=8, borderaxespad=0.0)
    for ax in axes[len(methods):]:
        ax.set_visible(False)
    fig.suptitle(f"{what}Test episode {e}: paths in each method's final test set — "
                 f"{run_title(run)}")
    return fig


def figure_gamma_study(run: Run, study: List[Method]) -> Figure:
    """The gamma study over r: Delta q, misdetection, the last step's radius and collisions."""
    fig = Figure(figsize=(13.0, 9.0), layout="constrained")
    (ax_dq, ax_mis), (ax_q, ax_col) = fig.subplots(2, 2, sharex=True)
    colours = [matplotlib.colormaps["tab10"](i % 10) for i in range(len(study))]
    styles = ("-", "--", ":", "-.")
    rows = max(m.iterations + 1 for m in study)
    for m, colour in zip(study, colours):
        r = np.arange(m.iterations + 1)
        label = f"γ = {m.gamma:g}"
        dq = np.where(m.delta_q > 0, m.delta_q, np.nan)
        plot_series(ax_dq, r, dq, color=colour, marker="o", label=label)
        if 0 <= m.stop_iteration <= m.iterations and np.isfinite(dq[m.stop_iteration]):
            ax_dq.plot([m.stop_iteration], [dq[m.stop_iteration]], linestyle="none", marker="o",
                       markersize=14, markerfacecolor="none", markeredgecolor=colour,
                       label=f"{label}: stop (r = {m.stop_iteration})")
        plot_series(ax_mis, r, m.metrics["misdetection"], color=colour, marker="D", label=label)
        plot_series(ax_col, r, m.metrics["collision"], color=colour, marker="s", label=label)
        for n, j in enumerate(run.calibrated_agents):
            plot_series(ax_q, r, m.q[:, j, -1], color=colour, marker="o", markersize=3.5,
                        linestyle=styles[n % len(styles)], label=f"{label}, agent j = {j}")
    ax_dq.axhline(run.phi, color="black", linestyle="--", linewidth=1.2,
                  label=f"stopping threshold φ = {run.phi:g}")
    ax_dq.set_yscale("log")
    ax_dq.set_ylabel("Δq [m]  (log scale)")
    ax_dq.set_title(r"$\Delta q = \max_j \|\hat q^{(r)}_j - q^{(r-1)}_j\|_2$", fontsize=10)
    ax_mis.axhline(100.0 * run.epsilon, color="black", linestyle="--", linewidth=1.2,
                   label=f"100·ε = {100.0 * run.epsilon:g} %")
    ax_mis.set_ylabel("misdetection, all steps [%]")
    ax_mis.set_title("misdetection on the test set of row r", fontsize=10)
    ax_q.set_ylabel(rf"$q^{{(r)}}_{{j,H}}$ [m] (step k = H = {run.horizon})")
    ax_q.set_title("the last step's radius over the iterations (drift past the stop?)",
                   fontsize=10)
    unit = "agent-episodes" if run.collision_unit == "agent-episode" else "episodes"
    ax_col.set_ylabel(f"collision [% of {unit}]")
    ax_col.set_title("collisions on the test set of row r", fontsize=10)
    for ax in (ax_dq, ax_mis, ax_q, ax_col):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="best")
        integer_iterations(ax, rows)
    for ax in (ax_q, ax_col):
        ax.set_xlabel(r"iteration r (policy $\pi(q^{(r)})$)")
    fig.suptitle(f"The γ study: ICP run past its stop — {run_title(run)}")
    return fig


# ----------------------------------------------------------------------------- driver


def write_report(run: Run, out_dir: str, episodes: List[int], quiet: bool) -> List[str]:
    os.makedirs(out_dir, exist_ok=True)
    written = []

    def emit(fig: Figure, name: str):
        written.append(save(fig, out_dir, name))
        if not quiet:
            print(written[-1])

    methods = run.methods
    for name in Q_FIGURE_METHODS:
        if name in methods:
            emit(figure_q(run, methods[name]), f"q_{name}.png")
    iterative = [methods[m] for m in ITERATIVE_METHODS if m in methods]
    missing = [m for m in ITERATIVE_METHODS if m not in methods]
    if missing:
        warn(f"no /methods/{' or /methods/'.join(missing)} in the run: their q, convergence, "
             "metrics and misdetection figures are left out")
    if iterative:
        emit(figure_convergence(run, iterative), "convergence.png")
    for m in iterative:
        emit(figure_metrics(run, m), f"metrics_{m.name}.png")
        emit(figure_misdetection_steps(run, m), f"misdetection_steps_{m.name}.png")
    for m in run.study:
        emit(figure_q(run, m), f"q_{m.name}.png")
    if run.study:
        emit(figure_gamma_study(run, run.study), "gamma_study.png")
    if "bcp" in methods:
        for case, what in (("deadlock", "BCP deadlock (Fig. 2, case I). "),
                           ("deviation", "BCP large deviation (Fig. 2, case II). ")):
            if case not in run.cases:
                warn(f"no {case} case among BCP's test episodes: case_{case}_ep<e>.png is left out")
                continue
            e = run.cases[case]
            shown = [methods[m] for m in CASE_METHODS if m in methods and e in methods[m].episodes]
            emit(figure_trajectories(run, e, shown, what), f"case_{case}_ep{e}.png")
    for e in episodes:
        shown = [m for m in methods.values() if e in m.episodes]
        absent = [m.label for m in methods.values() if e not in m.episodes]
        if absent:
            warn(f"test episode {e} is not in the final test set of {', '.join(absent)}"
                 + ("" if shown else "; trajectories_ep%d.png is left out" % e))
        if shown:
            emit(figure_trajectories(run, e, shown), f"trajectories_ep{e}.png")
    return written


HEADLINE = [("collision", "collision %"), ("misdetection", "misdetection %"),
            ("success", "success %")]


def write_seed_report(path: str, out_dir: str, quiet: bool) -> List[str]:
    """Figures of a multi-seed run file (docs/file_format.md, "Multi-seed run files")."""
    os.makedirs(out_dir, exist_ok=True)
    written = []
    with open_run(path) as f:
        seeds = [int(s) for s in require_dataset(f, "/seed_list")]
        methods = [as_text(m) for m in require_dataset(f, "/summary/comparison/method")]
        eps = f["/seeds/%d" % seeds[0]].attrs.get("epsilon") if seeds else None
        fig = Figure(figsize=(4.2 * len(HEADLINE), 3.8))
        axes = fig.subplots(1, len(HEADLINE))
        x = np.arange(len(methods))
        for ax, (name, label) in zip(axes, HEADLINE):
            mean = require_dataset(f, f"/summary/comparison/{name}/mean", (len(methods),))
            half = require_dataset(f, f"/summary/comparison/{name}/half_width", (len(methods),))
            ax.bar(x, np.nan_to_num(mean), color="#9ecae1", edgecolor="#3182bd",
                   yerr=np.nan_to_num(half), capsize=5, label="mean, 95 % interval")
            for i, m in enumerate(methods):
                values = []
                for s in seeds:
                    g = f"/seeds/{s}/methods/{m}"
                    final = int(require_attr(require_group(f, g), "final_iteration"))
                    values.append(float(require_dataset(f, f"{g}/metrics/{name}")[final]))
                ax.plot(np.full(len(values), i), values, "k.", alpha=0.6,
                        label="one seed" if i == 0 else None)
            if name == "misdetection" and eps is not None:
                ax.axhline(100 * float(eps), color="r", ls="--", lw=1, label="100 epsilon")
            ax.set_xticks(x)
            ax.set_xticklabels([METHOD_LABELS.get(m, m.upper()) for m in methods])
            ax.set_ylabel(label)
            ax.grid(axis="y", alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle(f"{path}: {len(seeds)} seeds")
        fig.tight_layout()
        written.append(save(fig, out_dir, "seeds_headline.png"))
        iterative = [m for m in ITERATIVE_METHODS if m in methods]
        if iterative:
            fig = Figure(figsize=(4.2 * len(iterative), 3.4))
            axes = fig.subplots(1, len(iterative), squeeze=False)
            for ax, m in zip(axes[0], iterative):
                stops = require_dataset(f, f"/summary/methods/{m}/stop_iteration", (len(seeds),))
                top = max([int(v) for v in stops] + [1])
                labels = [str(r) for r in range(1, top + 1)] + ["never"]
                counts = [int(np.sum(stops == r)) for r in range(1, top + 1)]
                counts.append(int(np.sum(stops < 0)))
                ax.bar(np.arange(len(labels)), counts, color="#a1d99b", edgecolor="#31a354")
                ax.set_xticks(np.arange(len(labels)))
                ax.set_xticklabels(labels)
                ax.set_xlabel("stopping iteration r")
                ax.set_ylabel("seeds")
                ax.set_title(m.upper())
                ax.yaxis.get_major_locator().set_params(integer=True)
            fig.tight_layout()
            written.append(save(fig, out_dir, "seeds_stop_iteration.png"))
    if not quiet:
        for w in written:
            print(w)
    return written


def warn(message: str):
    print(f"endocp_report.py: warning: {message}", file=sys.stderr)


def episode_list(text: str) -> List[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got '{text}'")
    if not values or any(v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected non-negative episode indices, got '{text}'")
    return list(dict.fromkeys(values))


def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog="endocp_report.py",
        description="Write PNG figures for one `endocp reproduce` run file "
                    "(HDF5, format \"endocp-run\").",
        epilog=__doc__[__doc__.index("q_<m>.png"):__doc__.index("Run with")].rstrip(),
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", metavar="RUN.h5", help="run file written by `endocp reproduce`")
    parser.add_argument("--out", metavar="DIR",
                        help="output directory (default: <RUN stem>_report/ next to RUN.h5; "
                             "created if needed)")
    parser.add_argument("--episodes", type=episode_list, default=[0, 1], metavar="E[,E...]",
                        help="test episodes for trajectories_ep<e>.png (default: 0,1)")
    parser.add_argument("--quiet", action="store_true",
                        help="do not print the path of each written PNG")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    out_dir = args.out
    if out_dir is None:
        stem = os.path.splitext(os.path.basename(args.run))[0]
        out_dir = os.path.join(os.path.dirname(os.path.abspath(args.run)), f"{stem}_report")
    try:
        with open_run(args.run) as f:
            layout = as_text(f.attrs["layout"]) if "layout" in f.attrs else ""
        if layout == "seeds":
            write_seed_report(args.run, out_dir, args.quiet)
            return 0
        run = load_run(args.run, args.episodes)
    except RunFileError as err:
        print(f"endocp_report.py: error: {err}", file=sys.stderr)
        return 2
    except RunDataError as err:
        print(f"endocp_report.py: error: {args.run}: {err}", file=sys.stderr)
        return 1
    write_report(run, out_dir, args.episodes, args.quiet)
    return 0


if __name__ == "__main__":
    sys.exit(main())
