"""Sim-vs-real replay analysis of recorded bags: the paper's Tables I and II from MCAP files.

Pure: numpy, matplotlib (Agg canvas, no pyplot), rosbags, mcap and tentacle_model; no
rclpy. The package's analysis is three modules:

* :mod:`tentacle_policy.bag_reader`: a bag (MCAP file or rosbag2 directory; a killed
  recorder's file mended first) -> per-topic time series, episode events and designs,
  and what a bag must hold;
* this module: the episodes, their errors, Tables I and II, the command -> camera lag,
  camera vs truth, and :func:`analyze_bags`, which runs it all;
* :mod:`tentacle_policy.analysis_report`: report.md, the CSVs, the plots and the printed
  tables (:func:`format_tables`).

Every public name of the three is importable from here.

Only a complete episode is a result: one with an END whose outcome is ``reached`` or
``timeout`` and that sent all its steps. An aborted episode (a fault, stale inputs, a stop,
a policy error) and one without END (a killed node) are listed in episodes.csv with their
reason and counted beside Table I (``aborted``), never averaged into a table.

Per episode (START..END of one id, in one bag):

* final distance: ‖end_effector − goal‖ of the last end_effector sample at or before END;
* Table II (a) ``measured_winch``: at each joint_states sample, the model at the measured
  winch angles (linearly interpolated at the sample's stamp) against the measured joint
  angles and the measured end effector (interpolated at the same stamp): the model's own
  error, with the servo's tracking error removed;
* Table II (b) ``same_commands`` (the paper's sense): the model driven by the recorded
  winch command sequence, compared with the measured state at the end of each step (the
  last sample before the next command, or before END): what a policy trained in
  simulation would see differ on the rig, servo and camera lag included.

The model is quasi-static: the equilibrium ``solve(design, θ_A)`` depends only on the
winch angles (it handles a saturated winch itself), so stepping it through the commands
from the start state is ``solve`` at each command.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from tentacle_interfaces.contract import EVENT_END, EVENT_START, OUTCOME_NAMES, OUTCOME_VALUES, is_result
from tentacle_model import TendonDesign, end_effector, solve
from tentacle_model.commands import clamp_to_limits
from tentacle_policy.excitation import EXCITATION_NAME
from tentacle_policy.analysis_report import plot_distances, plot_histograms, plot_rollouts, write_csv, write_report
from tentacle_policy.bag_reader import MODES, AnalysisError, BagData, design_at, read_bag
# re-exported: importable from here as before the split
from tentacle_policy.analysis_report import PAPER_TABLE1, PAPER_TABLE2, format_tables  # noqa: F401
from tentacle_policy.bag_reader import MCAP_MAGIC, REQUIRED, TYPES, EpisodeEvent, Series  # noqa: F401

TABLE1_COLUMNS = ("policy", "mode", "n", "mean_mm", "std_mm", "median_mm", "max_mm", "aborted")
TABLE2_COLUMNS = ("policy", "mode", "kind", "n", "joint_error_rad", "end_effector_error_mm")
EPISODE_COLUMNS = ("bag", "episode_id", "policy", "mode", "goal_x_m", "goal_y_m", "final_distance_mm",
                   "outcome", "complete", "reason", "steps", "horizon", "duration_s")
KINDS = ("measured_winch", "same_commands")

LAG_MAX_S = 1.0  # s, the longest command -> camera delay looked for
LAG_MOVE_RAD = 0.02  # rad, a command the model says moves a joint by more than this counts
LAG_SEEN_RAD = 0.005  # rad, a joint change the camera sees (its noise: median 0.0005 rad)


# --- episodes --------------------------------------------------------------------------------
@dataclasses.dataclass
class Episode:
    """One episode of one bag, with its per-sample errors (arrays: one value per sample/step)."""

    bag: str
    id: int
    policy: str
    policy_id: str
    mode: str
    goal: np.ndarray  # (2,) m
    t_start: float
    t_end: float | None  # None: no END (incomplete)
    outcome: str
    reason: str = ""  # why it ended, as published ("" in bags from before the field)
    steps_sent: int = -1  # control steps sent, as published (-1: not recorded)
    horizon: int = -1  # control steps it was to run (-1: not recorded)
    published_distance_m: float = math.nan
    final_distance_mm: float = math.nan
    design: TendonDesign | None = None
    joint_a: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))  # rad, per joint_states sample
    tip_a: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))  # mm
    joint_b: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))  # rad, per command step
    tip_b: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))  # mm
    camera: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))  # rad, camera vs truth
    steps: list = dataclasses.field(default_factory=list)  # (t_k, measured θ_J (N,), model θ_J (N,))
    distance: tuple = (np.zeros(0), np.zeros(0))  # (t since START s, ‖tip − goal‖ mm)

    @property
    def ended(self) -> bool:
        return self.t_end is not None

    @property
    def complete(self) -> bool:
        """A result: ended reached or timeout, every step sent (see the module docstring)."""
        return self.ended and is_result(OUTCOME_VALUES.get(self.outcome, -1), self.steps_sent, self.horizon)

    @property
    def why_left_out(self) -> str:
        if not self.ended:
            return "no END (the policy node stopped or the recording was cut)"
        if not is_result(OUTCOME_VALUES.get(self.outcome, -1), self.horizon, self.horizon):
            return self.reason or self.outcome
        return f"{self.steps_sent} of {self.horizon} steps sent"

    @property
    def reason_text(self) -> str:
        """What episodes.csv and the report say of why it ended: the published reason, or for
        an episode that is no result and published none, why it was left out."""
        return (self.reason or self.why_left_out) if not self.complete else self.reason

    @property
    def duration_s(self) -> float:
        return self.t_end - self.t_start if self.ended else math.nan


def policy_name(policy_id: str) -> str:
    """``"<name>@<12 hex>"`` -> name (the whole string when there is no '@')."""
    return policy_id.split("@", 1)[0]


def _mode(event) -> str:
    """``excitation`` for an excitation run (policy_id ``excitation@...``), else open or closed."""
    if policy_name(event.policy_id) == EXCITATION_NAME:
        return "excitation"
    return "closed" if event.closed_loop else "open"


def pair_episodes(bag: BagData) -> list[Episode]:
    """START/END events of one id paired in time order; a START without END is incomplete.

    Each episode gets the design in force at its START (:func:`design_at`).
    """
    episodes, open_ = [], {}
    for e in bag.events:
        if e.event == EVENT_START:
            if e.id in open_:
                episodes.append(open_.pop(e.id))  # restarted: the first one never ended
            open_[e.id] = Episode(bag=bag.path.name, id=e.id, policy=policy_name(e.policy_id),
                                  policy_id=e.policy_id, mode=_mode(e),
                                  goal=np.asarray(e.goal, dtype=np.float64), t_start=e.t, t_end=None,
                                  outcome="incomplete", design=design_at(bag, e.t))
        elif e.event == EVENT_END:
            if e.id not in open_:
                bag.notes.append(f"{bag.path}: END of episode {e.id} without its START, ignored")
                continue
            ep = open_.pop(e.id)
            ep.t_end, ep.outcome = e.t, OUTCOME_NAMES.get(e.outcome, f"outcome_{e.outcome}")
            ep.published_distance_m, ep.reason, ep.steps_sent, ep.horizon = \
                e.final_distance, e.reason, e.steps, e.horizon
            episodes.append(ep)
        else:
            bag.notes.append(f"{bag.path}: episode {e.id} event {e.event} is neither START nor END, ignored")
    episodes += open_.values()
    episodes.sort(key=lambda ep: ep.t_start)
    for ep in episodes:
        if not ep.complete:
            bag.notes.append(f"{bag.path}: episode {ep.id} ({ep.mode}) {ep.outcome}: {ep.why_left_out}; "
                             "left out of the tables")
    return episodes


def _mean_abs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean over joints (the last axis) of |a − b|, rad: (K,) for (K, N) arrays, a scalar for (N,)."""
    return np.abs(a - b).mean(axis=-1)


def model_at_commands(design: TendonDesign, commands: np.ndarray) -> np.ndarray:
    """(K, N) joint angles, rad, the model reaches for winch commands (K, M), rad.

    A command beyond the winch limits is clamped to them first with
    ``tentacle_model.commands.clamp_to_limits``, as the sim and the driver do; ``solve`` then stalls a
    saturated winch itself.
    """
    return np.asarray(solve(design, clamp_to_limits(commands, design.winch_limits)[0]).joint_angles)


def analyse_episode(bag: BagData, ep: Episode) -> None:
    """Fill the final distance and the per-sample errors of one complete episode."""
    design, lengths = ep.design, ep.design.link_lengths
    t0, t1 = ep.t_start, ep.t_end
    # final distance: the last end_effector sample at or before END
    i = bag.tip.last_in(-math.inf, t1, include_stop=True)
    if i >= 0:
        ep.final_distance_mm = 1e3 * float(np.linalg.norm(bag.tip.values[i] - ep.goal))
    inside = (bag.tip.t >= t0) & (bag.tip.t <= t1)
    ep.distance = (bag.tip.t[inside] - t0, 1e3 * np.linalg.norm(bag.tip.values[inside] - ep.goal, axis=1))

    sel = (bag.joints.t >= t0) & (bag.joints.t <= t1)
    t_j, q_j = bag.joints.t[sel], bag.joints.values[sel]
    # (a) the model at the measured winch angles, at each camera sample
    winch = bag.winches.interpolate(t_j)
    ok = np.all(np.isfinite(winch), axis=1)
    if ok.any():
        model = np.asarray(solve(design, winch[ok]).joint_angles)
        ep.joint_a = _mean_abs(model, q_j[ok])
        tip = bag.tip.interpolate(t_j[ok])
        has_tip = np.all(np.isfinite(tip), axis=1)
        ep.tip_a = 1e3 * np.linalg.norm(end_effector(model[has_tip], lengths) - tip[has_tip], axis=1)
    # camera vs truth (emulated rig): the truth interpolated at the camera stamps
    if bag.truth is not None and len(bag.truth):
        truth = bag.truth.interpolate(t_j)
        has = np.all(np.isfinite(truth), axis=1)
        ep.camera = _mean_abs(q_j[has], truth[has])
    # (b) the model through the recorded commands, against the state at the end of each step
    c_sel = (bag.commands.t >= t0) & (bag.commands.t < t1)
    t_c, commands = bag.commands.t[c_sel], bag.commands.values[c_sel]
    if len(t_c) == 0:
        return
    model = model_at_commands(design, commands)  # (K, N)
    model_tip = end_effector(model, lengths)
    joint_b, tip_b = [], []
    for k in range(len(t_c)):
        last = k == len(t_c) - 1
        stop = t1 if last else t_c[k + 1]
        # the last sample of the step; one stamped before command k cannot show it
        j = bag.joints.last_in(t_c[k], stop, include_stop=last)
        if j >= 0:
            joint_b.append(float(_mean_abs(bag.joints.values[j], model[k])))
            ep.steps.append((float(t_c[k]), bag.joints.values[j], model[k]))
        p = bag.tip.last_in(t_c[k], stop, include_stop=last)
        if p >= 0:
            tip_b.append(1e3 * float(np.linalg.norm(bag.tip.values[p] - model_tip[k])))
    ep.joint_b, ep.tip_b = np.asarray(joint_b), np.asarray(tip_b)
    missing = len(t_c) - len(joint_b)
    if missing:
        bag.notes.append(f"{bag.path}: episode {ep.id}: {missing} of {len(t_c)} command steps have no "
                         "joint_states sample between that command and the next; left out of (b)")


def estimate_lag(bags_episodes: list[tuple[BagData, list[Episode]]], mode: str) -> tuple[float, int]:
    """Command -> camera delay τ (s) of one mode: the median onset delay, and the steps used.

    For each command of the mode's episodes that the model says moves some joint by more
    than LAG_MOVE_RAD, the onset is the stamp of the first joint_states sample (capture
    time) after the command that differs from the last sample before it by more than
    LAG_SEEN_RAD (well above the camera's noise), within LAG_MAX_S. τ is their median: the
    driver's cycle, the servo's start and the camera's frame period, but not the model's
    static error on a real chain (an amplitude, not a time), which moved a least-squares fit
    of levels to 0.8 s in open loop on the emulated rig.
    """
    onsets = []
    for bag, episodes in bags_episodes:
        if len(bag.commands) == 0 or len(bag.joints) == 0:
            continue
        models: dict[str, np.ndarray] = {}  # one solve per command and design, not per episode
        for ep in episodes:
            if not ep.complete or ep.mode != mode:
                continue
            key = ep.design.digest()
            if key not in models:
                models[key] = model_at_commands(ep.design, bag.commands.values)
            model = models[key]
            t_j, q = bag.joints.t, bag.joints.values
            for k in np.flatnonzero((bag.commands.t >= ep.t_start) & (bag.commands.t <= ep.t_end)):
                if k == 0 or np.abs(model[k] - model[k - 1]).max() <= LAG_MOVE_RAD:
                    continue
                t_c = bag.commands.t[k]
                before = np.searchsorted(t_j, t_c, side="right") - 1
                if before < 0:
                    continue
                after = np.flatnonzero((t_j > t_c) & (t_j <= t_c + LAG_MAX_S))
                moved = after[np.abs(q[after] - q[before]).max(axis=1) > LAG_SEEN_RAD]
                if len(moved):
                    onsets.append(t_j[moved[0]] - t_c)
    if not onsets:
        return math.nan, 0
    return float(np.median(onsets)), len(onsets)


# --- tables ----------------------------------------------------------------------------------
def _groups(episodes: list[Episode]):
    keys = sorted({(ep.policy, ep.mode) for ep in episodes if ep.complete},
                  key=lambda k: (k[0], MODES.index(k[1]) if k[1] in MODES else len(MODES)))  # excitation last
    return [(k, [ep for ep in episodes if ep.complete and (ep.policy, ep.mode) == k]) for k in keys]


def table1(episodes: list[Episode]) -> list[dict]:
    """Final distance to the goal per policy and mode, mm (std: sample, ddof=1; 0 for n = 1)."""
    rows = []
    for (policy, mode), group in _groups(episodes):
        if mode == "excitation":  # no goal to reach: in Table II only
            continue
        d = np.array([ep.final_distance_mm for ep in group if np.isfinite(ep.final_distance_mm)])
        if len(d) == 0:
            continue
        rows.append({"policy": policy, "mode": mode, "n": len(d), "mean_mm": float(d.mean()),
                     "std_mm": float(d.std(ddof=1)) if len(d) > 1 else 0.0,
                     "median_mm": float(np.median(d)), "max_mm": float(d.max()),
                     "aborted": sum(not ep.complete and (ep.policy, ep.mode) == (policy, mode) for ep in episodes)})
    return rows


def left_out(episodes: list[Episode]) -> list[dict]:
    """The episodes that are no result (aborted, cut short, no END), one row each with the reason."""
    return [{"policy": ep.policy, "mode": ep.mode, "episode_id": ep.id, "outcome": ep.outcome,
             "reason": ep.why_left_out} for ep in episodes if not ep.complete]


def _episode_means(group, attr) -> np.ndarray:
    values = [getattr(ep, attr) for ep in group]
    return np.array([v.mean() for v in values if len(v)])


def table2(episodes: list[Episode]) -> list[dict]:
    """Sim-vs-real error per policy, mode and kind: the mean of each episode, then over episodes.

    n is the number of episodes with a joint error; joint_error_rad is the mean |Δθ| over
    joints (rad), end_effector_error_mm the mean tip distance (mm; NaN without end_effector).
    """
    rows = []
    for (policy, mode), group in _groups(episodes):
        for kind, (jattr, tattr) in zip(KINDS, (("joint_a", "tip_a"), ("joint_b", "tip_b"))):
            joint, tip = _episode_means(group, jattr), _episode_means(group, tattr)
            if len(joint) == 0:  # n counts the episodes with a joint error: no row of n = 0
                continue
            rows.append({"policy": policy, "mode": mode, "kind": kind, "n": len(joint),
                         "joint_error_rad": float(joint.mean()) if len(joint) else math.nan,
                         "end_effector_error_mm": float(tip.mean()) if len(tip) else math.nan})
    return rows


def camera_table(episodes: list[Episode]) -> list[dict]:
    """Camera joint angles against the truth (emulated rig), mean |Δθ| rad, per policy and mode."""
    rows = []
    for (policy, mode), group in _groups(episodes):
        means = _episode_means(group, "camera")
        if len(means):
            rows.append({"policy": policy, "mode": mode, "n": len(means), "joint_error_rad": float(means.mean())})
    return rows


def episode_rows(episodes: list[Episode]) -> list[dict]:
    return [{"bag": ep.bag, "episode_id": ep.id, "policy": ep.policy, "mode": ep.mode,
             "goal_x_m": float(ep.goal[0]), "goal_y_m": float(ep.goal[1]),
             "final_distance_mm": ep.final_distance_mm, "outcome": ep.outcome, "complete": ep.complete, "reason": ep.reason_text, "steps": ep.steps_sent, "horizon": ep.horizon,
             "duration_s": ep.duration_s}
            for ep in episodes]


# --- the whole analysis ----------------------------------------------------------------------
def analyze_bags(bags: list[Path | str], out_dir: Path | str, design: TendonDesign | None = None) -> dict:
    """Analyse the bags together and write report.md, the CSVs and the plots into ``out_dir``.

    Args:
        bags: rosbag2 bag directories (or single MCAP files) of recorded episodes; each is analysed on
            its own, the tables pool the episodes of all of them.
        out_dir: created if missing; a killed recorder's bag is mended into ``out_dir/recovered``.
        design: overrides the bags' designs for every episode.

    Returns:
        dict with ``table1``, ``table2``, ``episodes`` (lists of row dicts keyed as the CSV
        columns, SI units but distances in mm as the column names say), ``lag_s`` (mode ->
        command-to-camera lag, s), ``camera_vs_truth`` (rows policy, mode, n,
        joint_error_rad; empty without true_joint_states), ``left_out`` (rows policy, mode,
        episode_id, outcome, reason: the episodes that are no result), ``lag_samples`` (mode ->
        joint_states samples in the lag fit), ``notes`` (list of str), ``plots`` (Paths of
        the PNGs) and ``report`` (Path of report.md).

    Raises:
        AnalysisError: a bag the analysis cannot use (the message names the file and the rule).
    """
    if not bags:
        raise AnalysisError("no bag given")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data, all_episodes, pairs = [], [], []
    for path in bags:
        bag = read_bag(path, out, design)
        episodes = pair_episodes(bag)
        if not episodes:
            raise AnalysisError(f"{bag.path}: no episode START message on {bag.topics['episode']}")
        for ep in episodes:
            if ep.complete:
                analyse_episode(bag, ep)
                if math.isfinite(ep.final_distance_mm) and math.isfinite(ep.published_distance_m) \
                        and abs(ep.final_distance_mm - 1e3 * ep.published_distance_m) > 1.0:
                    bag.notes.append(f"{bag.path}: episode {ep.id}: final distance {ep.final_distance_mm:.2f} mm "
                                     f"from end_effector, {1e3 * ep.published_distance_m:.2f} mm published")
                if not math.isfinite(ep.final_distance_mm):
                    bag.notes.append(f"{bag.path}: episode {ep.id}: no end_effector sample before its END; "
                                     "no final distance")
        data.append(bag)
        pairs.append((bag, episodes))
        all_episodes += episodes
    lag, lag_samples, notes = {}, {}, [n for bag in data for n in bag.notes]
    for mode in MODES:
        if any(ep.complete and ep.mode == mode for ep in all_episodes):
            lag[mode], lag_samples[mode] = estimate_lag(pairs, mode)
            if math.isnan(lag[mode]):
                notes.append(f"lag ({mode}): not estimated: no command moved a joint by more than "
                             f"{LAG_MOVE_RAD:g} rad with camera frames around it")
    result = {"table1": table1(all_episodes), "table2": table2(all_episodes), "episodes": episode_rows(all_episodes),
              "left_out": left_out(all_episodes),
              "lag_s": lag, "lag_samples": lag_samples, "camera_vs_truth": camera_table(all_episodes), "notes": notes}
    write_csv(out / "table1.csv", TABLE1_COLUMNS, result["table1"])
    write_csv(out / "table2.csv", TABLE2_COLUMNS, result["table2"])
    write_csv(out / "episodes.csv", EPISODE_COLUMNS, result["episodes"])
    plots = {}
    for title, name, fn in (("Rollouts: recorded (purple) over simulated (grey) chain", "rollout.png", plot_rollouts),
                            ("Distance to goal over time", "distance_to_goal.png", plot_distances),
                            ("Per-sample errors", "error_histograms.png", plot_histograms)):
        written = fn(all_episodes, out / name)
        if written is not None:
            plots[title] = written
    result["plots"] = list(plots.values())
    result["report"] = write_report(result, data, all_episodes, out, plots)
    return result


__all__ = ["AnalysisError", "analyze_bags", "format_tables", "read_bag", "PAPER_TABLE1", "PAPER_TABLE2",
           "TABLE1_COLUMNS", "TABLE2_COLUMNS", "EPISODE_COLUMNS"]
