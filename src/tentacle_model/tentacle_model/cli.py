"""``tentacle-model``: solve, plot and benchmark a design from the command line.

    tentacle-model solve DESIGN --winch A1 A2 ... [--json]
    tentacle-model plot DESIGN --out DIR [--winch A1 A2 ...]
    tentacle-model manifold-error DESIGN [--actions 100] [--max-iter 500] [--seed 0] [--json]
    tentacle-model urdf DESIGN [--out FILE]

DESIGN is a design YAML file (e.g. config/designs/paper_initial.yaml). Winch angles in
rad; output in SI units (rad, m, N, J). Exit code 0 on success, 2 on a usage error, an
invalid design or wrong winch values (one line on stderr, no traceback).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from .design import TendonDesign
from .paths import DESIGNS, resolve_input
from .equilibrium import solve
from .kinematics import end_effector

PROG = "tentacle-model"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("solve", help="equilibrium of the chain for one winch command")
    p.add_argument("design", help="design YAML file")
    p.add_argument("--winch", type=float, nargs="+", required=True, metavar="A",
                   help="winch angles θ_A, rad, one per winch")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")

    p = sub.add_parser("plot", help="write chain.png, workspace.png and manifold.png")
    p.add_argument("design", help="design YAML file")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--winch", type=float, nargs="+", metavar="A",
                   help="winch angles θ_A, rad, one per winch (default: a few spread over the range)")

    p = sub.add_parser("manifold-error",
                       help="paper Sec. V-C: literal SLSQP from random starts vs. the exact solver")
    p.add_argument("design", help="design YAML file")
    p.add_argument("--actions", type=int, default=100, help="random winch commands (default 100)")
    p.add_argument("--max-iter", type=int, default=500, help="SLSQP iterations (default 500)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")

    p = sub.add_parser("urdf", help="write the URDF robot model of the design")
    p.add_argument("design", help="design YAML file")
    p.add_argument("--out", type=Path, help="output file (default: standard output)")
    return parser


def _command(design: TendonDesign, values) -> np.ndarray:
    wa = np.asarray(values, dtype=np.float64)
    if wa.shape != (design.num_winches,):
        raise ValueError(f"--winch: this design has M={design.num_winches} winches, "
                         f"got {wa.size} value(s)")
    return wa


def default_commands(design: TendonDesign) -> np.ndarray:
    """A few commands spread over what the chain can follow, (K, M) rad.

    Each winch alone at 75 % of its followable travel (the smaller of its upper winch
    limit and the angle at which the chain reaches its stops), then all at 50 %.
    """
    capacity = design.flexion_radii @ design.joint_limits[:, 1] / design.winch_radii
    reach = np.minimum(design.winch_limits[:, 1], capacity)
    alone = 0.75 * np.diag(reach)
    return np.vstack([alone, 0.5 * reach[None, :]])


def _fmt(values) -> str:
    return " ".join(f"{v:.6g}" for v in np.ravel(values))


def _solve(design: TendonDesign, args) -> int:
    wa = _command(design, args.winch)
    eq = solve(design, wa)
    tip = end_effector(eq.joint_angles, design.link_lengths)
    out = {
        "winch_angles": wa.tolist(),
        "joint_angles": eq.joint_angles.tolist(),
        "end_effector": tip.tolist(),
        "slack": eq.slack.tolist(),
        "tension": (eq.tension + 0.0).tolist(),  # + 0.0: no "-0"
        "energy": float(eq.energy),
        "saturated": bool(eq.saturated),
        "effective_winch_angles": eq.effective_winch_angles.tolist(),
        "converged": bool(eq.converged),
        "units": {"winch_angles": "rad", "joint_angles": "rad", "end_effector": "m (x, y, base frame)",
                  "slack": "m", "tension": "N", "energy": "J", "effective_winch_angles": "rad"},
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"joint angles (rad):  {_fmt(out['joint_angles'])}")
    print(f"end effector x y (m): {_fmt(out['end_effector'])}")
    print(f"slack (m):           {_fmt(out['slack'])}")
    print(f"tension (N):         {_fmt(out['tension'])}")
    print(f"energy (J):          {out['energy']:.6g}")
    sat = f"yes, winches held at {_fmt(out['effective_winch_angles'])} rad" if out["saturated"] else "no"
    print(f"saturated:           {sat}")
    return 0


def _plot(design: TendonDesign, args) -> int:
    from . import plots  # matplotlib only when plotting

    commands = default_commands(design) if args.winch is None else _command(design, args.winch)[None, :]
    args.out.mkdir(parents=True, exist_ok=True)
    paths = [plots.plot_chain(design, commands, args.out / "chain.png"),
             plots.plot_workspace(design, args.out / "workspace.png")]
    if design.num_joints >= 3:
        paths.append(plots.plot_energy_manifold(design, commands[-1], args.out / "manifold.png"))
    else:
        print(f"{PROG}: note: manifold.png skipped, it needs N >= 3 joints (design has "
              f"{design.num_joints})", file=sys.stderr)
    for path in paths:
        print(path)
    return 0


def _manifold_error(design: TendonDesign, args) -> int:
    from .baseline import manifold_error

    if args.actions < 1 or args.max_iter < 1:
        raise ValueError("--actions and --max-iter must be >= 1")
    t0 = time.perf_counter()
    result = manifold_error(design, num_actions=args.actions, max_iter=args.max_iter, seed=args.seed)
    result["total_time_s"] = time.perf_counter() - t0
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"literal SLSQP (paper eq. 5-7, random start) vs. exact solve, {result['num_actions']} "
          f"followable commands, {result['max_iter']} iterations, seed {result['seed']}:")
    print(f"  mean |joint error|: {result['mean_abs_error']:.4f} rad (max {result['max_abs_error']:.4f})")
    print(f"  commands off by > 0.01 rad: {100 * result['fraction_wrong']:.0f} %")
    print(f"  SLSQP reported success: {100 * result['fraction_reported_success']:.0f} %")
    print(f"  time per SLSQP solve: {1e3 * result['mean_time_s']:.2f} ms "
          f"({result['mean_iterations']:.1f} iterations); total {result['total_time_s']:.2f} s")
    return 0


def _urdf(design: TendonDesign, args) -> int:
    from .urdf import design_urdf

    text = design_urdf(design)
    if args.out is None:
        sys.stdout.write(text)
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(args.out)
    return 0


def main(argv=None) -> int:
    """Run the command line; returns the exit code (never raises for bad input)."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # argparse already printed its usage message
        return int(exc.code) if isinstance(exc.code, int) else 2
    try:
        design = TendonDesign.from_yaml(resolve_input(args.design, *DESIGNS, field="design"))  # from any directory
        commands = {"solve": _solve, "plot": _plot, "manifold-error": _manifold_error, "urdf": _urdf}
        return commands[args.command](design, args)
    except (OSError, yaml.YAMLError, ValueError) as exc:  # DesignError is a ValueError
        message = " ".join(str(exc).split())
        print(f"{PROG}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
