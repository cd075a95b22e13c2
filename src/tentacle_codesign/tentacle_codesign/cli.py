"""``tentacle-codesign``: train and evaluate co-designed reaching policies (no ROS needed).

    tentacle-codesign train --run-dir DIR [--config FILE] [--method NAME]
                            [--goal X Y | --paper-goal A B] [--budget STEPS] [--seed S]
                            [--num-envs E] [--design YAML] [--checkpoint-every K]
                            [--resume] [--stop-after N] [--threads T]
    tentacle-codesign evaluate --design YAML --policy POLICY.pt [--episodes N] [--seed S] [--builds N]
                               [--out DIR] [--json]
    tentacle-codesign export RUN_DIR --name NAME [--pitch MM_PER_TURN] [--root DIR] [--force]
    tentacle-codesign reproduce DIR [--run NAME]
    tentacle-codesign finetune --policy DIR --design identified.yaml --run-dir DIR --name NAME
                               [--root DIR] [--budget STEPS] [--uncertainty-scale K] [--threads T]
    tentacle-codesign cmaes --config FILE --run-dir DIR [--threads T]
    tentacle-codesign experiment e2 --config FILE --run-dir DIR [--method NAME] [--threads T]
    tentacle-codesign experiment e1 --config FILE --run-dir DIR [--jobs J]
    tentacle-codesign experiment e1|e2|e3 --config FILE --run-dir DIR --seeds 0-4 [--jobs J]
    tentacle-codesign experiment manifold --config FILE --run-dir DIR

``train`` methods (the inner methods of tentacle_codesign.registry; ``--help`` lists them):
``fixed`` trains the policy on the base design (the paper's baseline); ``direct`` co-designs
by gradients through the exact solver (tentacle_codesign.direct); ``morph`` co-designs
through a neural hardware proxy with CMA-ES extraction (tentacle_codesign.morph).
``export`` writes config/designs/NAME.yaml, config/designs/NAME_fabrication.md and
config/policies/NAME/{policy.pt (TorchScript), policy.json} under --root (default: the
current directory, i.e. the repository root) (tentacle_codesign.export).
``cmaes`` is baseline (c): CMA-ES over the design with a policy trained per candidate
(tentacle_codesign.cmaes); its run directory takes evaluate and export like any run. Every
outer method of the registry is a subcommand of its name like it.
``experiment e2 --method`` takes the registry's co-design methods.
``experiment`` runs one of the paper's experiments from its config (config/codesign/e2.yaml)
and writes report.md, PNG and results.json into --run-dir (tentacle_codesign.experiments).
Goals: ``--goal`` in our base frame (m); ``--paper-goal`` in the paper's coordinates,
mapped (a, b) -> (b, a). Command-line options override the config file (config/codesign/).
Exit code 0 on success, 2 on a usage or configuration error (one line on stderr), 130 when
interrupted (a checkpoint is written first; ``--resume`` continues).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

from tentacle_model import DesignError, TendonDesign

from . import registry
from .env import paper_goal_to_base
from .experiments import e2_methods
from .robust import as_built
from .training import Run, RunConfig, evaluate, load_config, load_policy

PROG = "tentacle-codesign"
DEFAULT_DESIGN = "config/designs/paper_initial.yaml"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train", help="train a policy (and a design, for --method direct) into a run directory")
    p.add_argument("--run-dir", required=True, type=Path, help="output directory of the run")
    p.add_argument("--config", type=Path, help="run configuration YAML (see config/codesign/)")
    p.add_argument("--method", choices=registry.names("inner"),
                   help="; ".join(f"{s.name}: {s.summary}" for s in registry.methods("inner")))
    goal = p.add_mutually_exclusive_group()
    goal.add_argument("--goal", type=float, nargs=2, metavar=("X", "Y"), help="goal in the base frame, m")
    goal.add_argument("--paper-goal", type=float, nargs=2, metavar=("A", "B"),
                      help="goal in the paper's coordinates, m (mapped to (B, A))")
    p.add_argument("--budget", type=int, help="environment steps")
    p.add_argument("--seed", type=int)
    p.add_argument("--num-envs", type=int, help="parallel environments")
    p.add_argument("--design", help=f"base design YAML (default {DEFAULT_DESIGN})")
    p.add_argument("--checkpoint-every", type=int, help="updates between checkpoints")
    p.add_argument("--resume", action="store_true", help="continue the run in --run-dir from its checkpoint")
    p.add_argument("--stop-after", type=int, metavar="N",
                   help="stop after N updates of this invocation (checkpoint written; continue with --resume)")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads, overriding the config's (default: the config's, else 1)")

    p = sub.add_parser("evaluate", help="deterministic rollouts of a policy on the exact model of a design")
    p.add_argument("--design", required=True, help="design YAML")
    p.add_argument("--policy", required=True, help="policy.pt written by train")
    p.add_argument("--episodes", type=int, default=20, help="episodes (random goals / initial states)")
    p.add_argument("--seed", type=int, default=12345)
    p.add_argument("--out", type=Path, help="also write evaluation.json and evaluation.md here")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--builds", type=int, default=0, metavar="N",
                   help="also on N fresh builds (±0.1 mm R^F and L, ±0.2 mm l_pre), without and with the rig's "
                        "sensing, beside each build's floor (a fixed-goal policy)")

    p = sub.add_parser("export", help="design file, TorchScript policy + metadata and fabrication sheet of a run")
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a finished run directory")
    p.add_argument("--name", required=True, help="export name (config/designs/NAME.yaml, config/policies/NAME/)")
    p.add_argument("--pitch", type=float, metavar="MM_PER_TURN",
                   help="lead-screw pitch of the pre-tension sliders, mm per turn (adds slider turns)")
    p.add_argument("--root", type=Path, default=Path("."), help="directory holding config/ (default: .)")
    p.add_argument("--force", action="store_true", help="overwrite an earlier export of the same name")

    p = sub.add_parser("experiment", help="run a paper experiment (E2) into a run directory")
    p.add_argument("name", choices=("e1", "e2", "e3", "manifold"), help="which experiment (e3: with --seeds)")
    p.add_argument("--config", required=True, type=Path, help="experiment config YAML (config/codesign/e2.yaml)")
    p.add_argument("--run-dir", required=True, type=Path, help="output directory (repeating the command resumes)")
    p.add_argument("--method", choices=e2_methods(), help="e2: override the config's co-design method")
    p.add_argument("--jobs", type=int, default=1, help="e1: runs trained at once, one local process each; "
                   "with --seeds: seeds run at once")
    p.add_argument("--seed", type=int, help="override the config's seed")
    p.add_argument("--builds", type=int, default=1000, metavar="N",
                   help="e1, e2: fresh builds per as-built evaluation in the report (0: none; default 1000)")
    p.add_argument("--seeds", metavar="A-B", help="run once per seed (e.g. 0-4) into RUN_DIR/seedS, then the "
                   "statistics over seeds (seeds_report.md)")
    p.add_argument("--ray", metavar="ADDRESS", help="e1: run the sweep as tasks on the Ray cluster at ADDRESS "
                   "(e.g. 10.0.0.5:6379, or auto) instead of local processes; results land in --run-dir alike")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads, overriding the config's (default: the config's, else 1)")

    p = sub.add_parser("reproduce", help="re-run one recorded training run and check it matches bit for bit")
    p.add_argument("dir", type=Path, metavar="DIR", help="a run directory, or a report's run directory holding runs")
    p.add_argument("--run", help="which sub-run of DIR (default: DIR itself, else its first)")

    p = sub.add_parser("finetune", help="continue an exported policy's training on an identified build")
    p.add_argument("--policy", required=True, type=Path, help="exported policy directory (config/policies/NAME)")
    p.add_argument("--design", required=True, type=Path, help="identified.yaml written by `identify`")
    p.add_argument("--run-dir", required=True, type=Path, help="output directory of the run")
    p.add_argument("--name", required=True, help="export name of the re-tuned policy")
    p.add_argument("--root", type=Path, default=None, help="directory to export config/ into (default: --run-dir)")
    p.add_argument("--budget", type=int, default=300_000, help="environment steps (default 300k)")
    p.add_argument("--uncertainty-scale", type=float, default=3.0,
                   help="build noise = this × the identified uncertainty (default 3)")
    p.add_argument("--seed", type=int, help="training seed (default: the policy's)")
    p.add_argument("--init-winch-noise", type=float, help="start-state noise, rad (default: the policy's)")
    p.add_argument("--refine-steps", type=int, default=200,
                   help="exact-gradient refinement steps of the actor after PPO (default 200; 0: none)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1; recorded in the run's config)")
    # an outer loop over training runs (baseline (c)) is a command of its own name (added last:
    # it may not take one of the names above)
    for spec in registry.methods("outer"):
        if spec.name in sub.choices:
            raise ValueError(f"method {spec.name!r}: an outer method's name is its subcommand, and "
                             f"`{PROG} {spec.name}` is taken")
        p = sub.add_parser(spec.name, help=spec.summary)
        p.add_argument("--config", required=True, type=Path,
                       help="run config YAML" + (f" with a {spec.section}: section" if spec.section else ""))
        p.add_argument("--run-dir", required=True, type=Path, help="output directory (repeating the command resumes)")
        p.add_argument("--threads", type=int, default=None, help="torch CPU threads, overriding the config's (default: the config's, else 1)")
    return parser


def _train_config(args) -> RunConfig:
    data = load_config(args.config) if args.config else {}
    data.setdefault("design", DEFAULT_DESIGN)
    task = dict(data.get("task") or {})
    if args.goal is not None or args.paper_goal is not None:
        for key in ("goal", "paper_goal", "goal_center", "paper_goal_center"):
            task.pop(key, None)
        task["goal"] = tuple(args.goal) if args.goal is not None else paper_goal_to_base(*args.paper_goal)
    data["task"] = task
    for key, value in (("method", args.method), ("budget_steps", args.budget), ("seed", args.seed),
                       ("num_envs", args.num_envs), ("design", args.design),
                       ("checkpoint_every", args.checkpoint_every), ("threads", args.threads)):
        if value is not None:
            data[key] = value
    if "method" not in data:
        raise ValueError(f"--method: required (one of {', '.join(registry.names('inner'))}) unless the config "
                         "file sets method")
    return RunConfig.from_dict(data)


def _train(args) -> int:
    if args.stop_after is not None and args.stop_after < 1:
        raise ValueError(f"--stop-after: must be >= 1, got {args.stop_after}")
    config = _train_config(args)
    run = Run(config, args.run_dir, log=lambda s: print(s, flush=True))
    run.train(resume=args.resume, stop_after=args.stop_after)
    return 0


def _evaluate(args) -> int:
    if args.episodes < 1:
        raise ValueError(f"--episodes: must be >= 1, got {args.episodes}")
    design = TendonDesign.from_yaml(args.design)
    agent, task, data = load_policy(args.policy)
    if agent.actor_logstd.numel() != design.num_winches or agent.obs_mean.numel() != (
            design.num_joints + design.num_winches + 2 + (2 if task.multi_goal else 0)):
        raise ValueError(f"--design: {args.design} has N={design.num_joints}, M={design.num_winches}, "
                         f"which does not match the policy's observation/action sizes")
    result = evaluate(agent, design, task, args.episodes, seed=args.seed)
    result["same_design_as_training"] = data.get("design_digest") == design.digest()
    if args.builds < 0:
        raise ValueError(f"--builds: must be >= 0, got {args.builds}")
    if args.builds and task.multi_goal:
        raise ValueError("--builds: needs a fixed-goal policy (a goal disk is evaluated by training's disk_evaluation)")
    if args.builds:
        result["as_built"] = as_built(agent, design, task, args.builds, seed=args.seed)
    summary = {k: v for k, v in result.items() if k not in ("final_distance_m", "goals_m", "tip_path_m")}
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "evaluation.json").write_text(json.dumps(result, indent=1))
        (args.out / "evaluation.md").write_text(
            f"# Evaluation\n\n- design: {args.design}\n- policy: {args.policy}\n"
            f"- same design as in training: {result['same_design_as_training']}\n\n"
            "| episodes | mean final distance, mm | median, mm | max, mm | within bonus radius |\n"
            "|---:|---:|---:|---:|---:|\n"
            f"| {result['episodes']} | {result['mean_final_distance_mm']:.2f} | "
            f"{result['median_final_distance_mm']:.2f} | {result['max_final_distance_mm']:.2f} | "
            f"{result['success_rate']:.0%} |\n")
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"episodes {result['episodes']}: final distance mean {result['mean_final_distance_mm']:.2f} mm, "
              f"median {result['median_final_distance_mm']:.2f} mm, max {result['max_final_distance_mm']:.2f} mm, "
              f"within {task.bonus_radius * 1e3:g} mm: {result['success_rate']:.0%}"
              + ("" if result["same_design_as_training"] else " (not the design it was trained on)"))
        labels = (("built", "as built"), ("sensed", "as built, rig sensing"), ("floor", "build floor"))
        for key, label in labels if "as_built" in result else ():
            r = result["as_built"][key]
            print(f"{label} ({args.builds} builds): median {r['median_mm']:.2f} mm, p95 {r['p95_mm']:.2f} mm, "
                  f"max {r['max_mm']:.2f} mm, within 2 mm: {r['within_2mm']:.0%}")
    return 0


def _reproduce(args) -> int:
    from .reproduce import reproduce
    recorded, differences = reproduce(args.dir, args.run, log=lambda s: print(s, flush=True))
    if not differences:
        print(f"reproduce: {recorded}: match, bit for bit (every policy tensor, the evaluation, the step counts)")
        return 0
    print(f"reproduce: {recorded}: MISMATCH, {len(differences)} difference(s):")
    for d in differences[:20]:
        print(f"  {d}")
    return 1


def _finetune(args) -> int:
    from .finetune import finetune
    from tentacle_model.paths import POLICIES, resolve_input
    # a directory (working directory first) or a shipped policy's name
    policy = resolve_input(args.policy, *POLICIES, field="--policy", accept=lambda p: (p / "policy.json").is_file())
    paths = finetune(policy, args.design, args.run_dir, args.name, args.root or args.run_dir, args.budget,
                     args.uncertainty_scale, args.seed, args.init_winch_noise,
                     args.refine_steps, args.threads, log=lambda s: print(s, flush=True))
    for kind in ("design", "policy", "metadata"):
        print(f"{kind}: {paths[kind]}")
    return 0


def _export(args) -> int:
    from .export import export_run
    paths = export_run(args.run_dir, args.name, args.root, args.pitch, force=args.force)
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    return 0


def _outer(args) -> int:
    """An outer method's command (``cmaes``): its loop from the config file, --threads overriding."""
    config = load_config(args.config)
    if args.threads is not None:
        config["threads"] = int(args.threads)
    registry.get(args.command, kind="outer").cls.run(config, args.run_dir, log=lambda s: print(s, flush=True))
    return 0


def _experiment(args) -> int:
    from .experiments import run_e1, run_e2, run_manifold
    log = lambda s: print(s, flush=True)  # noqa: E731
    if args.seeds is not None:
        from .seeds import parse_seeds, run_seeds
        run_seeds(args.name, args.config, args.run_dir, parse_seeds(args.seeds), jobs=args.jobs, method=args.method,
                  threads=args.threads, log=log)
        return 0
    if args.name == "e3":
        raise ValueError("experiment e3: give --seeds (a single E3 run is `tentacle-codesign train --config ...`)")
    # training runs take their thread count from the config (--threads overrides it there);
    # the manifold analysis trains nothing and follows --threads directly
    torch.set_num_threads(args.threads or 1)
    if args.name == "e1":
        run_e1(args.config, args.run_dir, jobs=args.jobs, log=log, ray_address=args.ray, threads=args.threads,
               seed=args.seed, builds=args.builds)
    elif args.name == "manifold":
        run_manifold(args.config, args.run_dir, log=log)
    else:
        run_e2(args.config, args.run_dir, method=args.method, log=log, threads=args.threads, seed=args.seed,
               builds=args.builds)
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    commands = {"train": _train, "evaluate": _evaluate, "export": _export, "experiment": _experiment,
                "finetune": _finetune, "reproduce": _reproduce, **{name: _outer for name in registry.names("outer")}}
    try:
        return commands[args.command](args)
    except (ValueError, DesignError, FileNotFoundError, IsADirectoryError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
