"""Output of the replay analysis: report.md, the CSVs, the plots and the printed tables.

Pure: numpy and matplotlib (an Agg canvas per figure, no pyplot: a library must not
change the global backend); no rclpy. The inputs are what :mod:`tentacle_policy.analysis`
computes: its result dict (row dicts keyed as the CSV columns, distances in mm, angles in
rad, the lag in s) and its :class:`~tentacle_policy.analysis.Episode` records; the bags'
contents are :class:`~tentacle_policy.bag_reader.BagData`.

* :func:`format_tables`: Tables I and II beside the paper's numbers, plain text (the CLI);
* :func:`write_csv`: one table as CSV, floats written so that they read back exactly;
* :func:`plot_rollouts`, :func:`plot_distances`, :func:`plot_histograms`: the PNGs;
* :func:`write_report`: report.md, with all of the above and the notes.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from tentacle_model import forward_kinematics
from tentacle_policy.bag_reader import MODES

if TYPE_CHECKING:  # annotations only: analysis imports this module
    from tentacle_policy.analysis import Episode
    from tentacle_policy.bag_reader import BagData

# The paper's numbers (TentaMorph, Tables I and II), mm and rad. Table II prints the end
# effector error in "m"; values of 10-17 can only be mm for a chain a third of a metre long.
PAPER_TABLE1 = {  # stage -> mode -> (mean, std), mm, 20 episodes each
    "pulley radii": {"open": (13.27, 7.28), "closed": (6.30, 2.87)},
    "preloads": {"open": (21.27, 7.26), "closed": (12.97, 4.39)},
}
PAPER_TABLE2 = {"open": (0.176, 17.523), "closed": (0.0932, 10.877)}  # mode -> (rad, mm)

COLORS = {"open": "tab:orange", "closed": "tab:blue", "excitation": "tab:green"}  # mode -> plot colour


# --- text ----------------------------------------------------------------------------------
def _fmt(value, digits: int = 4) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.{digits}f}"
    return str(value)


def _aligned(header: Sequence[str], rows: list[Sequence]) -> list[str]:
    cells = [list(map(str, header))] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    return ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in cells]


def _md_table(header: Sequence[str], rows: list[Sequence]) -> list[str]:
    return ["| " + " | ".join(map(str, header)) + " |", "|" + "---|" * len(header)] + \
        ["| " + " | ".join(map(str, r)) + " |" for r in rows]


def _paper1(mode: str) -> list[str]:
    return [f"{PAPER_TABLE1[s][mode][0]:.2f} ± {PAPER_TABLE1[s][mode][1]:.2f}" for s in PAPER_TABLE1]


def _table1_cells(result: dict) -> list[list]:
    """Table I rows as cells beside the paper's two stages (report and printed table alike)."""
    return [[r["policy"], r["mode"], r["n"], _fmt(r["mean_mm"], 2), _fmt(r["std_mm"], 2), _fmt(r["median_mm"], 2),
             _fmt(r["max_mm"], 2), r["aborted"], *_paper1(r["mode"])] for r in result["table1"]]


EMPTY = "  (no rows: no complete episode had the samples this table needs; see the notes)"
EMPTY_EXCITATION = "  (no rows: excitation episodes have no goal to reach; they are in Table II only)"


def _empty1(result: dict) -> str:
    """Why Table I has no row: only excitation runs, or no complete episode with a distance."""
    modes = {r["mode"] for r in result.get("episodes", []) if r.get("complete")}
    return EMPTY_EXCITATION if modes == {"excitation"} else EMPTY


def _left_out_lines(result: dict) -> list[str]:
    """Why each episode that is no result was left out, counted by policy, mode and reason."""
    counts: dict[tuple, int] = {}
    for r in result.get("left_out", []):
        key = (r["policy"], r["mode"], r["outcome"], r["reason"])
        counts[key] = counts.get(key, 0) + 1
    return [f"  {n} × {p} {m} {o}: {why}" for (p, m, o, why), n in counts.items()]


def _table2_cells(result: dict) -> list[list]:
    """Table II rows as cells; the paper's numbers beside kind same_commands (its sense), else "-"."""
    rows = []
    for r in result["table2"]:
        paper = PAPER_TABLE2.get(r["mode"]) if r["kind"] == "same_commands" else None  # none for excitation
        rows.append([r["policy"], r["mode"], r["kind"], r["n"], _fmt(r["joint_error_rad"]),
                     _fmt(r["end_effector_error_mm"], 3), f"{paper[0]:g}" if paper else "-",
                     f"{paper[1]:g}" if paper else "-"])
    return rows


def format_tables(result: dict) -> str:
    """Table I and Table II as aligned plain text beside the paper's numbers (what the CLI prints)."""
    lines = ["Table I: final distance to the goal (mm), per policy and mode, complete episodes only"]
    lines += _aligned(["policy", "mode", "n", "mean", "std", "median", "max", "aborted", "paper pulley radii",
                       "paper preloads"], _table1_cells(result)) if result["table1"] else [_empty1(result)]
    lines += ["  (paper: mean ± std of 20 real episodes per stage and mode)"]
    if result.get("left_out"):
        lines += [f"  left out, no result: {len(result['left_out'])} episode(s)"] + _left_out_lines(result)
    lines += ["", "Table II: sim-vs-real error, mean over each episode, then over episodes"]
    lines += _aligned(["policy", "mode", "kind", "n", "joint (rad)", "end eff. (mm)", "paper joint (rad)",
                       "paper end eff. (mm)"], _table2_cells(result)) if result["table2"] else [EMPTY]
    lines.append("  (the paper's Table II compares real and simulated states of the same action sequence: "
                 "kind same_commands)")
    lag = ", ".join(f"{m} {_fmt(v * 1e3, 1)} ms" for m, v in result["lag_s"].items())
    lines.append(f"command -> camera lag: {lag or 'not estimated'}")
    for r in result.get("camera_vs_truth", []):
        lines.append(f"camera vs truth, {r['policy']} {r['mode']}: {_fmt(r['joint_error_rad'], 5)} rad "
                     f"({r['n']} episodes)")
    return "\n".join(lines)


# --- files ---------------------------------------------------------------------------------
def write_csv(path: Path, columns: Sequence[str], rows: list[dict]) -> None:
    """``columns`` as the header, then one line per row dict (floats as repr: they read back exactly)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for r in rows:
            # repr: the shortest text that reads back as the same float (numpy scalars included)
            writer.writerow([repr(float(r[c])) if isinstance(r[c], float) else r[c] for c in columns])


def new_figure(width: float, height: float):
    """A matplotlib Figure of width × height inches on its own Agg canvas (the reports' figures)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=110)
    FigureCanvasAgg(fig)  # Agg canvas, no pyplot: a library must not change the global backend
    return fig


def save_figure(fig, path: Path) -> Path:
    """Lay out and write ``fig`` to ``path`` (PNG by its suffix); returns the path."""
    fig.tight_layout()
    fig.savefig(path)
    return path


def plot_rollouts(episodes: list[Episode], path: Path, steps: int = 5) -> Path | None:
    """The paper's rollout figure: the recorded chain (purple, forward kinematics of the
    measured joint angles at the end of each step) over the simulated chain of the same
    commands (grey), at ``steps`` steps of the first episode of each mode."""
    chosen = [next((ep for ep in episodes if ep.complete and ep.mode == m and ep.steps), None) for m in MODES]
    chosen = [ep for ep in chosen if ep is not None]
    if not chosen:
        return None
    panels = []  # (row, col, episode, step index, simulated points, recorded points)
    for row, ep in enumerate(chosen):
        picks = sorted(set(np.linspace(0, len(ep.steps) - 1, min(steps, len(ep.steps))).round().astype(int)))
        for col, k in enumerate(picks):
            _, measured, model = ep.steps[k]
            panels.append((row, col, ep, k, forward_kinematics(model, ep.design.link_lengths),
                           forward_kinematics(measured, ep.design.link_lengths)))
    # one scale for every panel: the box around every chain and goal drawn
    xy = np.concatenate([np.concatenate([p[4], p[5]]) for p in panels] + [ep.goal[None] for ep in chosen])
    lo, hi = xy.min(axis=0) - 0.02, xy.max(axis=0) + 0.02
    fig = new_figure(2.6 * steps, 2.6 * len(chosen) * max(0.5, (hi[1] - lo[1]) / (hi[0] - lo[0])) + 0.6)
    for row, col, ep, k, simulated, recorded in panels:
        ax = fig.add_subplot(len(chosen), steps, row * steps + col + 1)
        ax.plot(simulated[:, 0], simulated[:, 1], "-o", color="0.65", lw=5, ms=6, label="simulated")
        ax.plot(recorded[:, 0], recorded[:, 1], "-o", color="purple", lw=1.8, ms=3, label="recorded")
        ax.plot(*ep.goal, "*", color="green", ms=10, label="goal")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title(f"{ep.mode} loop, episode {ep.id}\nstep {k + 1}/{len(ep.steps)}, "
                     f"t = {ep.steps[k][0] - ep.t_start:.2f} s", fontsize=8)
        ax.tick_params(labelsize=6)
        if row == 0 and col == 0:
            ax.legend(fontsize=6, loc="best")
    return save_figure(fig, path)


def plot_distances(episodes: list[Episode], path: Path) -> Path | None:
    """Distance from the measured end effector to the goal (mm) over each episode's time."""
    done = [ep for ep in episodes if ep.complete and len(ep.distance[0])]
    if not done:
        return None
    fig = new_figure(7, 4)
    ax = fig.add_subplot(1, 1, 1)
    labelled = set()
    for ep in done:
        label = None if ep.mode in labelled else ep.mode
        labelled.add(ep.mode)
        ax.plot(ep.distance[0], ep.distance[1], color=COLORS[ep.mode], lw=1, alpha=0.8, label=label)
    ax.set_xlabel("time since the episode's start (s)")
    ax.set_ylabel("distance to goal (mm)")
    ax.set_title("distance to goal, one line per episode")
    ax.legend()
    return save_figure(fig, path)


def plot_histograms(episodes: list[Episode], path: Path) -> Path | None:
    """Histograms of the per-sample (a) and per-step (b) errors, joints (rad) and tip (mm)."""
    done = [ep for ep in episodes if ep.complete]
    panels = [("joint_a", "(a) measured_winch: joint error (rad)"), ("joint_b", "(b) same_commands: joint error (rad)"),
              ("tip_a", "(a) measured_winch: end effector error (mm)"),
              ("tip_b", "(b) same_commands: end effector error (mm)")]
    if not any(len(getattr(ep, attr)) for ep in done for attr, _ in panels):
        return None
    fig = new_figure(9, 6)
    for i, (attr, title) in enumerate(panels):
        ax = fig.add_subplot(2, 2, i + 1)
        for mode, color in COLORS.items():
            values = [getattr(ep, attr) for ep in done if ep.mode == mode]
            values = np.concatenate(values) if values else np.zeros(0)
            if len(values):
                lo, hi = float(values.min()), float(values.max())
                pad = max(abs(hi), 1e-9) * 1e-3 if hi - lo < 1e-9 * max(abs(hi), 1.0) else 0.0
                ax.hist(values, bins=40, range=(lo - pad, hi + pad), alpha=0.6, color=color,
                        label=f"{mode} ({len(values)})")  # pad: a constant error still gets its bar
        ax.set_title(title, fontsize=9)
        ax.tick_params(labelsize=7)
        if ax.has_data():
            ax.legend(fontsize=7)
    return save_figure(fig, path)


def write_report(result: dict, bags: list[BagData], episodes: list[Episode], out: Path, plots: dict) -> Path:
    """``out/report.md``: inputs, Tables I and II beside the paper, lag, camera vs truth, episodes, plots, notes."""
    lines = ["# Sim-vs-real replay analysis", "", "## Inputs", ""]
    for bag in bags:
        counts = {"joint_states": len(bag.joints), "winch_states": len(bag.winches),
                  "winch_commands": len(bag.commands), "end_effector": len(bag.tip), "episode events": len(bag.events)}
        if bag.truth is not None:
            counts["true_joint_states"] = len(bag.truth)
        read = f" (read from the mended copy `{bag.read_path}`)" if bag.read_path != bag.path else ""
        lines.append(f"- `{bag.path}`{read}: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
        for t, d, source in bag.designs:
            lines.append(f"  - design from {source}: digest {d.digest()[:12]}, N={d.num_joints}, M={d.num_winches}")
    lines += ["", "## Table I: final distance to the goal (mm)", "",
              "Final distance = ‖measured end effector − goal‖ of the last end_effector sample at or before "
              "the episode's END stamp. std is the sample standard deviation (ddof = 1; 0 for n = 1). "
              "Complete episodes only (reached or timeout, every step sent); `aborted` counts the episodes of "
              "the same policy and mode that are no result (listed with their reasons below).", ""]
    lines += _md_table(["policy", "mode", "n", "mean", "std", "median", "max", "aborted", "paper, pulley-radii stage",
                        "paper, preload stage"], _table1_cells(result)) if result["table1"] else [_empty1(result).strip()]
    if result.get("left_out"):
        lines += ["", f"Left out, no result: {len(result['left_out'])} episode(s)", ""]
        lines += [f"- {line.strip()}" for line in _left_out_lines(result)]
    lines += ["", "Paper (Table I, 20 real episodes each, mean ± std): pulley-radii stage open 13.27 ± 7.28, "
              "closed 6.30 ± 2.87 mm; preload stage open 21.27 ± 7.26, closed 12.97 ± 4.39 mm.", "",
              "## Table II: sim-vs-real error", "",
              "Mean within each episode, then over the episodes (n). Joint error: mean |Δθ| over the joints (rad); "
              "end effector: distance between the model's tip and the measured one (mm).", "",
              "- `measured_winch` (a): at each joint_states sample, the model at the *measured* winch angles "
              "(interpolated linearly in time at the sample's stamp) against the measured joints and end effector "
              "(interpolated at the same stamp). It isolates the model's own error from the servo's.",
              "- `same_commands` (b): the model stepped through the episode's recorded winch_commands, against the "
              "measured state at the end of each step (the last sample before the next command, or before END; "
              "a step without a sample after its own command is left out, with a note). "
              "**This is the paper's Table II**: it compares the real robot's states with the simulated states of "
              "the same action sequence, so servo tracking and lag are part of its error.", ""]
    lines += _md_table(["policy", "mode", "kind", "n", "joint (rad)", "end effector (mm)", "paper joint (rad)",
                        "paper end effector (mm)"], _table2_cells(result)) if result["table2"] else [EMPTY.strip()]
    lines += ["", "Paper (Table II, 40 samples each): joint angle open 0.176 / closed 0.0932 rad; end effector "
              "open 17.523 / closed 10.877, printed as \"m\" but obviously mm (the chain is about 0.36 m long).", "",
              "Command → camera lag τ: the median, over the commands that move a joint by more than 0.02 rad in "
              "the model, of the time from the command to the first camera frame (by capture stamp) in which a "
              "joint has moved by more than 0.005 rad:", ""]
    for mode, lag in result["lag_s"].items():
        lines.append(f"- {mode}: {_fmt(lag * 1e3, 1)} ms ({result['lag_samples'].get(mode, 0)} commands)")
    if result.get("camera_vs_truth"):
        lines += ["", "## Camera vs truth (emulated rig)", "",
                  "Camera joint angles against `true_joint_states` interpolated at the camera stamps, "
                  "mean |Δθ| (rad).", ""]
        lines += _md_table(["policy", "mode", "n", "joint error (rad)"],
                           [[r["policy"], r["mode"], r["n"], _fmt(r["joint_error_rad"], 5)]
                            for r in result["camera_vs_truth"]])
    lines += ["", "## Episodes", ""]
    lines += _md_table(["bag", "id", "policy", "mode", "goal (m)", "final distance (mm)", "published (mm)",
                        "outcome", "reason", "duration (s)", "steps sent", "steps analysed"],
                       [[ep.bag, ep.id, ep.policy_id, ep.mode, f"({ep.goal[0]:.3f}, {ep.goal[1]:.3f})",
                         _fmt(ep.final_distance_mm, 2), _fmt(ep.published_distance_m * 1e3, 2) if ep.ended else "-",
                         ep.outcome, ep.reason_text,
                         _fmt(ep.duration_s, 2),
                         f"{ep.steps_sent} of {ep.horizon}" if ep.horizon >= 0 else "-", len(ep.steps)]
                        for ep in episodes])
    if plots:
        lines += ["", "## Plots", ""]
        for title, p in plots.items():
            lines += [f"### {title}", "", f"![{title}]({p.name})", ""]
    lines += ["", "## Notes", ""] + ([f"- {n}" for n in result["notes"]] or ["- none"])
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
