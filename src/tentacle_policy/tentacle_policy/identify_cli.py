"""``ros2 run tentacle_policy identify BAG... --design DESIGN.yaml --out DIR``: the built robot from its bags.

Reads the recorded episodes (an excitation run, :mod:`tentacle_policy.excitation`, shows the
whole workspace and at least one is required; policy episodes count too), takes one settled
sample per control step (the last camera sample before the next command, as Table II (b)
does, with the measured winch angles at its stamp), fits the build by least squares through
the exact model (:mod:`tentacle_policy.identify`) and writes into DIR:

* ``identified.yaml``: a valid TendonDesign of the build, its meta naming the source bags,
  the method, the residuals, the camera joint offsets, the uncertainty of each identified
  parameter (m, rad) and the unidentified ones apart;
* ``report.md``: fitted values with their Jacobian and bootstrap uncertainties (the bootstrap
  resamples episodes: with fewer than 2 it is not computed, and the report says so; and, with
  ``--truth``, the true values), which parameters the data do not constrain (singular values,
  null directions, "unidentified", strong correlations), residuals before and after per joint
  and at the tip, winding against unwinding, and the hysteresis floor (or why it was not
  measured);
* ``residuals.png`` (measured against model, before and after) and ``singular_values.png``.

Bad input: a message naming the file or flag and the rule, exit code 2. Data that cannot
identify the free parameters (too few settled samples per parameter, no excitation episode,
a rank-deficient Jacobian: :func:`tentacle_policy.identify.refusals`) are bad input too: exit
code 2, each broken rule named with its numbers, unless ``--force``; forced, the report marks
the parameters the data do not determine as unidentified. No rclpy.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from tentacle_model import DesignError, TendonDesign
from tentacle_model.paths import DESIGNS, InputNotFoundError, resolve_input
from tentacle_policy.analysis import pair_episodes
from tentacle_policy.analysis_report import new_figure, save_figure
from tentacle_policy.bag_reader import AnalysisError, BagData, read_bag
from tentacle_policy.identify import (DEFAULT_FREE, GROUPS, MIN_BOOTSTRAP_EPISODES, Fit, IdentifyError, Samples,
                                      bootstrap, fit, gauge, hysteresis_floor, identifiability, refusals,
                                      residuals, values_of)

CORRELATION_REPORTED = 0.9
#: a sample counts as settled when the step's joint samples over the SETTLED_WINDOW_S before it
#: spread by no more than SETTLED_MOTION_RAD (the policy node's settle rule for the joints:
#: 0.15 s, 0.004 rad); a step that ended by the settle timeout with the chain still moving is
#: left out. The winches need not be still: the model takes the measured winch angles as they are
SETTLED_WINDOW_S = 0.15
SETTLED_MOTION_RAD = 0.004


def samples_from_bag(bag: BagData, episode_offset: int = 0, only_excitation: bool = False) -> tuple[Samples, int]:
    """One settled sample per command step of every complete episode of ``bag`` (unsettled
    steps are left out, with a note in ``bag.notes``), and how many of the episodes that gave
    samples are excitation runs."""
    rows, unsettled, excitation = [], 0, set()
    for n, ep in enumerate(pair_episodes(bag)):
        if not ep.complete or (only_excitation and ep.mode != "excitation"):
            continue
        sel = (bag.commands.t >= ep.t_start) & (bag.commands.t < ep.t_end)
        t_c, cmds = bag.commands.t[sel], bag.commands.values[sel]
        prev = np.zeros(cmds.shape[1])  # every episode starts from the start state θ_A = 0
        for k in range(len(t_c)):
            last = k == len(t_c) - 1
            stop = ep.t_end if last else t_c[k + 1]
            j = bag.joints.last_in(t_c[k], stop, include_stop=last)
            winding = bool((cmds[k] - prev).sum() > 0)
            prev = cmds[k]
            if j < 0:
                continue
            t = bag.joints.t[j:j + 1]
            winch = bag.winches.interpolate(t)[0]
            # the step's own samples in the window (a fixed-period step on the sim graph may hold one)
            window = (bag.joints.t >= max(t_c[k], t[0] - SETTLED_WINDOW_S)) & (bag.joints.t <= t[0])
            moved = float(np.ptp(bag.joints.values[window], axis=0).max()) if window.sum() >= 2 else 0.0
            if not moved <= SETTLED_MOTION_RAD:
                unsettled += 1
                continue
            p = bag.tip.last_in(t_c[k], stop, include_stop=last)
            tip = bag.tip.values[p] if p >= 0 else np.full(2, np.nan)
            if np.all(np.isfinite(winch)) and np.all(np.isfinite(bag.joints.values[j])):
                rows.append((winch, bag.joints.values[j], tip, episode_offset + n, winding, cmds[k]))
                if ep.mode == "excitation":
                    excitation.add(n)
    if unsettled:
        bag.notes.append(f"{bag.path}: {unsettled} step(s) not settled at their last camera sample (a joint "
                         f"moved > {SETTLED_MOTION_RAD} rad within its last {SETTLED_WINDOW_S} s): left out")
    if not rows:
        raise AnalysisError(f"{bag.path}: no settled samples (no complete episode with commands and joint_states"
                            f"{' of an excitation run' if only_excitation else ''})")
    cols = list(zip(*rows))
    return Samples(np.array(cols[0]), np.array(cols[1]), np.array(cols[2]), np.array(cols[3], dtype=int),
                   np.array(cols[4], dtype=bool), np.array(cols[5])), len(excitation)


def _plot_residuals(design, fit_: Fit, samples: Samples, path: Path) -> Path:
    import torch

    from tentacle_policy.identify import predict
    fig = new_figure(10, 3.4)
    drawing = values_of(design, np.zeros(design.num_joints))
    with torch.no_grad():
        before = predict(design, drawing, samples.winch_angles)[0].numpy()
        after = predict(design, fit_.values, samples.winch_angles)[0].numpy()
    for j in range(design.num_joints):
        ax = fig.add_subplot(1, design.num_joints, j + 1)
        ax.plot(samples.joint_angles[:, j], before[:, j], ".", ms=3, label="drawing", alpha=0.6)
        ax.plot(samples.joint_angles[:, j], after[:, j], ".", ms=3, label="identified", alpha=0.6)
        lo, hi = samples.joint_angles[:, j].min(), samples.joint_angles[:, j].max()
        ax.plot([lo, hi], [lo, hi], "k-", lw=0.6)
        ax.set_title(f"joint {j + 1}: model vs measured (rad)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7)
    return save_figure(fig, path)


def _plot_singular_values(s: np.ndarray, path: Path) -> Path:
    fig = new_figure(5, 3)
    ax = fig.add_subplot(1, 1, 1)
    ax.semilogy(np.arange(1, len(s) + 1), np.maximum(s, 1e-18), "o-")
    ax.set_xlabel("index", fontsize=8)
    ax.set_ylabel("singular value (σ per tolerance step)", fontsize=8)
    ax.set_title("scaled Jacobian, every parameter free", fontsize=8)
    ax.tick_params(labelsize=7)
    return save_figure(fig, path)


def _fmt(v: float, group: str) -> str:
    return f"{v:.4f}" if group == "joint_offsets" else f"{1e3 * v:.4f}"


def _fmt_sd(v: float, group: str, identified: bool) -> str:
    if not identified:
        return "unidentified"  # a null direction: any spread shown would be the solver's, not the data's
    return _fmt(v, group) if math.isfinite(v) else "–"


#: what the "weakly constrained" line compares an uncertainty with: the fabrication tolerance
#: (m), 0.01 rad for a camera offset
TOLERANCE = {"joint_offsets": 1e-2}
TOLERANCE_M = 1e-4
NOT_MEASURED = ("not measured (no command was visited both winding and unwinding at the same measured winch "
                "angles; an excitation run visits most of its commands from both sides)")


def _rms(v: float) -> str:
    return f"{v:.4f}" if math.isfinite(v) else "no such step"


def _measured(floor: tuple) -> bool:
    return floor[1] > 0 and math.isfinite(floor[0])


def floor_text(floor: tuple) -> str:
    """The hysteresis floor (rad, commands) as a summary line states it."""
    return f"{floor[0]:.4f} rad" if _measured(floor) else NOT_MEASURED


def _constrained_lines(fit_: Fit, boot: np.ndarray, boot_why: str | None) -> list[str]:
    """The report's lines on the free parameters: their rank, which are unidentified, weakly
    constrained (by the bootstrap too where it ran) and strongly correlated."""
    entries, ok = fit_.layout.entries(), fit_.identified
    labels = [fit_.layout.label(g, idx) for g, idx in entries]
    lost = [lab for lab, k in zip(labels, ok) if not k]
    # "null direction" is the list above's word for the all-groups problem; these are the free ones
    lines = [f"- free parameters: rank {fit_.rank} of {len(labels)} (gauge {gauge(fit_.layout)}); unidentified "
             f"(each moves along a direction no measurement sees: the data do not determine it, its value is where "
             f"the fit left it): {', '.join(lost) if lost else 'none'}"]
    spread = np.fmax(fit_.stderr, boot)  # fmax: a NaN bootstrap leaves the Jacobian's
    weak = [lab for lab, k, u, (g, _) in zip(labels, ok, spread, entries)
            if k and not u <= TOLERANCE.get(g, TOLERANCE_M)]
    basis = "Jacobian only: bootstrap not computed" if boot_why else "the larger of Jacobian and bootstrap"
    lines.append(f"- weakly constrained (identified, uncertainty ({basis}) above the fabrication tolerance, 0.1 mm, "
                 f"or 0.01 rad): {', '.join(weak) if weak else 'none'}"
                 + (f"; not constrained at all: the unidentified {', '.join(lost)}" if lost else ""))
    idx = [k for k in range(len(labels)) if ok[k]]
    strong = [(labels[a], labels[b], fit_.correlation[a, b]) for i, a in enumerate(idx) for b in idx[i + 1:]
              if abs(fit_.correlation[a, b]) >= CORRELATION_REPORTED]
    lines.append(f"- correlations |ρ| ≥ {CORRELATION_REPORTED} (identified parameters): "
                 + (", ".join(f"{a}/{b} {c:+.2f}" for a, b, c in strong) if strong else "none"))
    return lines


def write_report(out: Path, design: TendonDesign, fit_: Fit, samples: Samples, bags: list[str], boot: np.ndarray,
                 ident, floor: tuple, truth: TendonDesign | None, wall: dict, notes: list[str] = (),
                 boot_why: str | None = None, forced: list[str] = ()) -> Path:
    lines = ["# Identification of the built robot", "",
             f"Bags: {', '.join(bags)}. {len(samples.winch_angles)} settled samples from "
             f"{len(np.unique(samples.episode))} episode(s). Method: Levenberg-Marquardt on the exact model's "
             f"Jacobian (torch forward mode), {fit_.iterations} iterations, converged: {fit_.converged}. "
             f"Noise scales from the residuals: σ_J = {fit_.sigma_joint_rad:.4g} rad, "
             f"σ_tip = {1e3 * fit_.sigma_tip_m:.3g} mm.", ""]
    if forced:
        lines += ["**Forced** (`--force`) past the rules these data break, so read the values with the "
                  "unidentified ones below in mind:", ""] + [f"- {r}" for r in forced] + [""]
    lines += ["Units: radii, lengths and l_pre in mm, camera offsets δ in rad. The winch radii R^A are held at the "
              "drawing (the gauge: R^A_i and the row R^F_i scale together without changing any joint angle), so R^F "
              "is identified relative to the drawn R^A; a true R^F is shown scaled the same way "
              "(R^F_true · R^A_drawing / R^A_true).", ""]
    head = "| parameter | drawing | identified | ± Jacobian | ± bootstrap |"
    sep = "|---|---:|---:|---:|---:|"
    if truth is not None:
        head += " true | identified − true |"
        sep += "---:|---:|"
        tv = values_of(truth, np.zeros(design.num_joints))
        tv["flexion_radii"] = truth.flexion_radii * (design.winch_radii / truth.winch_radii)[:, None]
    lines += [head, sep]
    drawing = values_of(design, np.zeros(design.num_joints))
    for k, (g, idx) in enumerate(fit_.layout.entries()):
        ok = bool(fit_.identified[k])
        row = (f"| {fit_.layout.label(g, idx)} | {_fmt(drawing[g][idx], g)} | {_fmt(fit_.x[k], g)} | "
               f"{_fmt_sd(fit_.stderr[k], g, ok)} | {_fmt_sd(boot[k], g, ok)} |")
        if truth is not None:
            row += (f" {_fmt(tv[g][idx], g)} | {_fmt(fit_.x[k] - tv[g][idx], g)} |" if g != "joint_offsets"
                    else " – | – |")
        lines.append(row)
    if boot_why:
        lines += ["", f"± bootstrap: {boot_why}."]
    lines += ["", "## What the data constrain", "",
              f"Rank {ident.rank} of {len(ident.labels)} (every group free, R^A included; singular values of the "
              f"Jacobian with each column scaled by a tolerance-sized step, in units of σ): "
              + ", ".join(f"{v:.3g}" for v in ident.singular_values) + ".", ""]
    for k, d in enumerate(ident.null_directions):
        lines.append(f"- null direction {k + 1} (not identifiable): " + ", ".join(f"{lab} {w:+.2f}" for lab, w in d))
    lines += _constrained_lines(fit_, boot, boot_why)
    b, a = fit_.before, fit_.after
    lines += ["", "## Residuals", "", "| | drawing | identified |", "|---|---:|---:|"]
    for j in range(design.num_joints):
        lines.append(f"| joint {j + 1} RMS (rad) | {b.joint_rms_rad[j]:.4f} | {a.joint_rms_rad[j]:.4f} |")
    lines += [f"| tip RMS (mm) | {1e3 * b.tip_rms_m:.3f} | {1e3 * a.tip_rms_m:.3f} |",
              f"| tip median (mm) | {1e3 * b.tip_median_m:.3f} | {1e3 * a.tip_median_m:.3f} |",
              f"| joints RMS, winding steps (rad) | {_rms(b.joint_rms_winding_rad)} | "
              f"{_rms(a.joint_rms_winding_rad)} |",
              f"| joints RMS, unwinding steps (rad) | {_rms(b.joint_rms_unwinding_rad)} | "
              f"{_rms(a.joint_rms_unwinding_rad)} |"]
    if truth is not None:
        tr = residuals(design, tv, samples)
        lines.append(f"| the true build in the exact model: joints RMS (rad) / tip RMS (mm) | "
                     f"{float(np.sqrt(np.mean(tr.joint_rms_rad ** 2))):.4f} / {1e3 * tr.tip_rms_m:.3f} | |")
    rms_after = float(np.sqrt(np.mean(a.joint_rms_rad ** 2)))
    if not _measured(floor):
        lines += ["", f"Hysteresis floor: {NOT_MEASURED}."]
    else:
        lines += ["", f"Hysteresis floor: {floor[0]:.4f} rad RMS over {floor[1]} commands visited winding and "
                  "unwinding (half the difference of the two branches, camera noise included). No single-valued "
                  "model, the exact model of any design included, can fit below it."]
    if _measured(floor) and floor[0] > 0.5 * rms_after:
        lines.append(f"The fit's joint RMS ({rms_after:.4f} rad) is within 2× of that floor: the remaining gap is "
                     "path dependence (capstan and joint friction, backlash) and the nonlinear band, which no "
                     "parameter of the exact model represents; the identified values are the best single-valued "
                     "model of this robot, not its true dimensions.")
    if notes:
        lines += ["", "Notes on the data:", ""] + [f"- {n}" for n in notes]
    lines += ["", "Wall time: " + ", ".join(f"{k} {v:.1f} s" for k, v in wall.items()) + ".", "",
              "![residuals](residuals.png) ![singular values](singular_values.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="identify", description=__doc__.split("\n\n")[0])
    ap.add_argument("bags", nargs="+", metavar="BAG", help="recorded bags (directories or .mcap files)")
    ap.add_argument("--design", required=True, metavar="DESIGN.yaml", help="the drawing: start point of the fit")
    ap.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    ap.add_argument("--free", default=",".join(DEFAULT_FREE),
                    help=f"comma-separated parameter groups to fit, of {','.join(GROUPS)} (default: all but the "
                         "gauge winch_radii)")
    ap.add_argument("--excitation-only", action="store_true", help="use only excitation episodes")
    ap.add_argument("--bootstrap", type=int, default=20, help="bootstrap refits over episodes (default 20)")
    ap.add_argument("--truth", metavar="BUILD.yaml", help="the true build, when known (emulated rig): compared")
    ap.add_argument("--force", action="store_true",
                    help="fit data that cannot identify the free parameters (refused otherwise, exit code 2); "
                         "the report marks what they do not determine as unidentified")
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if args.bootstrap < 2:
        print(f"identify: --bootstrap: must be >= 2, got {args.bootstrap}", file=sys.stderr)
        return 2
    try:
        # a path (working directory first) or a shipped design's name (tentacle_model.paths)
        design = TendonDesign.from_yaml(resolve_input(args.design, *DESIGNS, field="--design"))
        truth = TendonDesign.from_yaml(args.truth) if args.truth else None
    except (OSError, DesignError, yaml.YAMLError, InputNotFoundError) as exc:
        print(f"identify: {exc}", file=sys.stderr)
        return 2
    free = tuple(g.strip() for g in args.free.split(",") if g.strip())
    out = Path(args.out)
    wall, t0 = {}, time.perf_counter()
    try:
        out.mkdir(parents=True, exist_ok=True)
        parts, notes, excitation = [], [], 0
        for n, path in enumerate(args.bags):
            bag = read_bag(path, out, design)
            part, count = samples_from_bag(bag, episode_offset=1000 * n, only_excitation=args.excitation_only)
            parts.append(part)
            excitation += count
            notes += bag.notes
        samples = Samples.concatenate(parts)
        wall["reading"] = time.perf_counter() - t0
        broken = refusals(samples, design, free, excitation)
        if broken and not args.force:
            print("identify: refused, these data cannot identify the free parameters (--free " + ",".join(free)
                  + "):\n" + "".join(f"  - {r}\n" for r in broken) + "Record an excitation run (tentacle-experiment "
                  "--excitation), or pass --force to fit anyway (the report then marks what the data do not "
                  "determine as unidentified).", file=sys.stderr)
            return 2
        t1 = time.perf_counter()
        result = fit(samples, design, free=free)
        wall["fit"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        episodes = len(np.unique(samples.episode))
        boot, boot_why = np.full(len(result.x), np.nan), None
        if episodes >= MIN_BOOTSTRAP_EPISODES:
            boot = bootstrap(samples, design, result, n=args.bootstrap)
            wall["bootstrap"] = time.perf_counter() - t1
        else:
            boot_why = (f"not computed: the samples come from {episodes} episode, and the bootstrap resamples whole "
                        f"episodes (at least {MIN_BOOTSTRAP_EPISODES}; samples of one episode share its errors, so "
                        "resampling them singly would understate the spread)")
        ident = identifiability(result, samples)
        floor = hysteresis_floor(samples)
        identified = result.design()
    except (AnalysisError, IdentifyError, DesignError) as exc:
        print(f"identify: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"identify: {exc}", file=sys.stderr)
        return 2
    labels = [result.layout.label(g, i) for g, i in result.layout.entries()]
    meta = {"name": f"{Path(args.design).stem}_identified", "source_bags": [str(p) for p in args.bags],
            "drawing": str(args.design), "method": "Levenberg-Marquardt, exact model (tentacle_policy.identify)",
            "free": list(free), "samples": int(len(samples.winch_angles)),
            "camera_joint_offsets_rad": [float(v) for v in result.values["joint_offsets"]],
            "residuals_before": result.before.as_dict(), "residuals_after": result.after.as_dict(),
            "hysteresis_floor_rad": floor[0] if _measured(floor) else None,  # None: not measured (report says why)
            # the unidentified have no uncertainty to give: listed apart, not as a number
            "uncertainty_si": {lab: float(np.fmax(se, bs)) for lab, se, bs, ok in
                               zip(labels, result.stderr, boot, result.identified) if ok},
            "unidentified": [lab for lab, ok in zip(labels, result.identified) if not ok]}
    if broken:
        meta["forced_past"] = list(broken)
    identified.to_yaml(out / "identified.yaml", meta=meta)
    _plot_residuals(design, result, samples, out / "residuals.png")
    _plot_singular_values(ident.singular_values, out / "singular_values.png")
    wall["total"] = time.perf_counter() - t0
    report = write_report(out, design, result, samples, [str(p) for p in args.bags], boot, ident, floor, truth, wall,
                          notes, boot_why, broken)
    for note in notes:
        print(f"note: {note}")
    b, a = result.before, result.after
    print(f"identify: {len(samples.winch_angles)} samples; joint RMS {np.sqrt(np.mean(b.joint_rms_rad ** 2)):.4f} -> "
          f"{np.sqrt(np.mean(a.joint_rms_rad ** 2)):.4f} rad, tip RMS {1e3 * b.tip_rms_m:.2f} -> "
          f"{1e3 * a.tip_rms_m:.2f} mm; rank {ident.rank}/{len(ident.labels)}, "
          f"{len(meta['unidentified'])} unidentified; hysteresis floor {floor_text(floor)}")
    if broken:
        print(f"identify: forced past {len(broken)} refusal(s); see the report")
    print(f"identify: {out / 'identified.yaml'}, report {report} ({wall['total']:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
