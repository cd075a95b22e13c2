"""``tentacle-experiment`` (``ros2 run tentacle_bringup experiment``): the paper's rig protocol, end to end.

Runs an exported policy on a graph (``emulated``: the rig with an emulated servo bus and a
rendered camera; ``sim``: the sim node; ``rig``: the real hardware) the way the paper does
(Sec. IV-B, Tables I and II): N open-loop and N closed-loop episodes from the start state,
recorded to one bag, then the replay analysis (:mod:`tentacle_policy.analysis`) printing
Table I and Table II beside the paper's and writing the report.

Before the graph starts, the run directory gets what a lab prepares on the day:

- ``<policy>.yaml``: the design the policy was trained for (the rig is told it has it);
- emulated only: ``build.yaml``, the robot as actually built (every R^F, R^A, L and l_pre
  off by a seeded fabrication error, :func:`tentacle_sim.physical_chain.sample_build`),
  which the emulated servos and the rendered camera use and no product node sees; and the
  camera's tag calibration, measured the lab's way: the camera placed over the policy's
  workspace (:func:`camera_over_workspace`), a frame of the built chain held straight,
  rendered, then ``tentacle-vision-calibrate tags`` against the drawing.

Only a complete episode counts (it ran all its steps and ended reached or timeout; see
:mod:`tentacle_policy.analysis`). An aborted one (a fault, stale inputs, the start state not
reached, a policy error) is recorded with its reason and run again, up to ``--max-reruns``
re-runs per mode (default :data:`MAX_RERUNS`), so that the asked number completes.

Prints a progress line per episode, with the reason it ended; exit code 0 when the asked
episodes completed in every mode and the analysis was written, 1 when some did not (the
reasons are printed; the analysis of those that did is still written) or on a failure
(which node, which episode), 2 on bad arguments, 130 on SIGINT and 143 on SIGTERM.
"""
from __future__ import annotations

import argparse
import datetime
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
from tentacle_interfaces.contract import OUTCOME_NAMES, is_result
from tentacle_model.paths import (DEFAULT_CAMERA_INFO, DEFAULT_PHYSICAL_CHAIN, EMULATION, TAG_CALIBRATION_FILE, VISION,
                                  InputNotFoundError, resolve_input, user_output_dir)
from tentacle_policy.artifact import ArtifactError, PolicyArtifact

from .graphs import GRAPHS, GraphError, load_graph, parse_param_override
from .runner import GraphRunner, RunnerError

EXCITATION_TIMEOUT_S = 600.0
MAX_RERUNS = 3  # re-runs of aborted episodes per mode: more means the rig is not ready; say so


def describe_end(end) -> str:
    """How an episode ended, for the progress line: outcome, steps, distance and reason."""
    dist = f"{end.final_distance * 1e3:.2f} mm" if np.isfinite(end.final_distance) else "unknown"
    return (f"{OUTCOME_NAMES.get(end.outcome, end.outcome)} after {end.steps} of {end.horizon} steps, "
            f"final distance {dist}" + (f"; {end.reason}" if end.reason else ""))


TAG_MARGIN_M = 0.05  # half a tag and its quiet zone, plus the chain's width, around every point


def camera_over_workspace(artifact: PolicyArtifact, camera_file: str = DEFAULT_CAMERA_INFO,
                          excitation: bool = False) -> dict:
    """Where a lab puts the overhead camera for this policy: centred over the box the chain
    sweeps (the straight chain, which the calibration needs, and the policy's rollout on its
    model; with ``excitation``, also the model's poses along the excitation sequence) and high enough that the box plus ``TAG_MARGIN_M`` fits the image, at least the
    rig's 0.6 m. The camera's x axis runs along base y (the image's long side)."""
    from tentacle_model import forward_kinematics
    from tentacle_vision.camera import CameraModel

    cam = CameraModel.from_yaml(resolve_input(camera_file, *VISION, field="camera_file"))
    poses = [np.zeros((1, artifact.design.num_joints)), artifact.rollout_model()["joint_angles"]]
    if excitation:
        from tentacle_model import solve
        from tentacle_policy.excitation import excitation_plan
        poses.append(solve(artifact.design, excitation_plan(artifact.design)).joint_angles)
    points = forward_kinematics(np.vstack(poses), artifact.design.link_lengths).reshape(-1, 2)
    lo, hi = points.min(0) - TAG_MARGIN_M, points.max(0) + TAG_MARGIN_M
    fx, fy = cam.camera_matrix[0, 0], cam.camera_matrix[1, 1]
    half_x, half_y = 0.5 * cam.height / fy, 0.5 * cam.width / fx  # per m of height: base x, base y
    height = max(0.6, 0.5 * (hi - lo)[0] / half_x, 0.5 * (hi - lo)[1] / half_y)
    centre = 0.5 * (lo + hi)
    return {"camera_x": float(centre[0]), "camera_y": float(centre[1]), "camera_height": float(height)}


def prepare(artifact: PolicyArtifact, graph: str, out: Path, seed: int, physical_chain: str,
            excitation: bool = False, build_file: str | None = None) -> dict:
    """Write the run's design (and, emulated, the build and the camera calibration) into
    ``out``; returns the graph overrides {node: {param: value}} that use them."""
    out.mkdir(parents=True, exist_ok=True)
    design_file = out / f"{artifact.name}.yaml"
    artifact.design.to_yaml(design_file, meta={"name": artifact.name, "from_policy": artifact.policy_id})
    overrides = {"*": {"design_file": str(design_file)},
                 "policy_node": {"policy": str(artifact.directory.resolve())}}
    if graph != "emulated":
        return overrides
    from tentacle_sim import render_cli
    from tentacle_sim.physical_chain import sample_build
    from tentacle_vision import calibrate_cli

    if build_file:  # a robot built before (e.g. the one a policy was re-tuned for), not a new one
        from tentacle_model import TendonDesign
        build = TendonDesign.from_yaml(build_file)
        meta = {"name": "build", "from": str(build_file), "note": "the emulated robot as built, given by --build-file"}
    else:
        build = sample_build(artifact.design, seed=seed)
        meta = {"name": "build", "seed": seed, "design_digest": artifact.design.digest(),
                "note": "the emulated robot as built; only the emulator and the renderer see it"}
    build_file = out / "build.yaml"
    build.to_yaml(build_file, meta=meta)
    straight = out / "calibration" / "straight.png"
    straight.parent.mkdir(exist_ok=True)
    n = artifact.design.num_joints
    camera = camera_over_workspace(artifact, excitation=excitation)
    render_cli.main(["chain", "--angles", *["0"] * n, "--design", str(build_file), "--output", str(straight),
                     "--seed", str(seed), "--camera-x", repr(camera["camera_x"]), "--camera-y",
                     repr(camera["camera_y"]), "--height", repr(camera["camera_height"])])
    calibration = out / "calibration" / TAG_CALIBRATION_FILE
    code = calibrate_cli.main(["tags", "--image", str(straight), "--design", str(design_file),
                               "--output", str(calibration)])
    if code != 0:
        raise RuntimeError(f"tag calibration on {straight} failed (exit {code})")
    overrides.update({
        "bus_emulator": {"build_file": str(build_file), "physical_chain": physical_chain, "seed": seed},
        "render_publisher": {"design_file": str(build_file), "seed": seed, **camera},
        "joint_estimator": {"calibration_file": str(calibration)},
    })
    return overrides


class EpisodeClient:
    """Starts episodes on the policy node and hears how they end (its own rclpy context)."""

    def __init__(self, namespace: str):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from tentacle_interfaces.msg import Episode
        from tentacle_interfaces.srv import StartEpisode

        from tentacle_interfaces import contract

        self.StartEpisode = StartEpisode
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("experiment", context=self.ctx)
        self.lock, self.ends = threading.Lock(), {}
        self.node.create_subscription(Episode, f"{namespace}/episode", self._on_episode, contract.qos_profile("episode"))
        self.client = self.node.create_client(StartEpisode, f"{namespace}/policy_node/start_episode")
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on_episode(self, msg):
        if msg.event == 1:
            with self.lock:
                self.ends[msg.id] = msg

    def start(self, closed_loop: bool, repetitions: int, alive, timeout: float = 60.0, excitation: bool = False) -> int:
        """Queue episodes (``excitation``: the design's excitation sequence instead of the policy);
        retried while the node refuses for want of the design. Returns the first id."""
        deadline, why = time.monotonic() + timeout, "the start_episode service never appeared"
        while time.monotonic() < deadline:
            alive()
            if self.client.service_is_ready():
                future = self.client.call_async(self.StartEpisode.Request(
                    closed_loop=closed_loop, repetitions=repetitions, excitation=excitation))
                while not future.done() and time.monotonic() < deadline:
                    alive()
                    time.sleep(0.02)
                reply = future.result()
                if reply is not None and reply.success:
                    return reply.first_episode_id
                why = reply.message if reply is not None else "no reply"
                if reply is not None and "no design received yet" not in why:
                    raise RuntimeError(f"the policy node refused the episodes: {why}")
            time.sleep(0.2)
        raise RuntimeError(f"no episodes started within {timeout:g} s: {why}")

    def wait_end(self, episode_id: int, alive, timeout: float):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            alive()
            with self.lock:
                if episode_id in self.ends:
                    return self.ends[episode_id]
            time.sleep(0.05)
        raise RuntimeError(f"episode {episode_id} did not end within {timeout:g} s")

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()
        self.thread.join(timeout=5)


def run(args) -> int:
    artifact = PolicyArtifact.load(args.policy)
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    name = f"{artifact.name}_{args.graph}_seed{args.seed}_{stamp}"
    out = Path(args.out or user_output_dir("runs") / "experiment" / name).resolve()
    bags = Path(args.bags or user_output_dir("bags")).resolve()
    bag = bags / name  # a rosbag2 bag directory: NAME/metadata.yaml, NAME/NAME_0.mcap
    overrides = prepare(artifact, args.graph, out, args.seed, str(resolve_input(
        args.physical_chain, *EMULATION, field="--physical-chain")) if args.physical_chain else "",
        excitation=args.excitation, build_file=args.build_file)
    overrides["recorder"] = {"output_dir": str(bags), "bag_name": bag.name}
    if args.excitation:  # ~120 steps of ~0.7 s: more than a policy episode's 120 s budget
        overrides.setdefault("policy_node", {})["episode_timeout_s"] = EXCITATION_TIMEOUT_S
        args.episode_timeout = max(args.episode_timeout, EXCITATION_TIMEOUT_S + 60.0)
    for text in args.param:
        node, key, value = parse_param_override(text)
        overrides.setdefault(node, {})[key] = value
    graph = load_graph(args.graph, overrides)
    kinds = ["excitation"] if args.excitation else ["open", "closed"]
    print(f"experiment: {artifact.policy_id} on the {args.graph} graph, "
          f"{' + '.join(f'{args.episodes} {k}' for k in kinds)} episodes, seed {args.seed}; run directory {out}",
          flush=True)
    quiet = (lambda node, stream, line: None) if not args.verbose else None
    t0 = time.monotonic()
    with GraphRunner(graph, on_line=quiet) as runner:
        runner.start(timeout=90.0)

        def alive():
            died = runner.poll()
            if died is not None:
                raise RuntimeError(f"node {died[0]} exited with code {died[1]} during the experiment; "
                                   f"its last lines:\n" + "\n".join(runner.output(died[0])[-15:]))
        # DDS matches each end separately: the recorder must hear the policy node's topics
        # before the first episode, or its first messages are not in the bag.
        for topic in ("episode", "winch_commands"):
            runner.wait_for_output("recorder", rf"{topic}: \d+ publisher", timeout=30.0)
        client = EpisodeClient(graph.namespace)
        try:
            short = [run_mode(client, kind, args, alive, t0) for kind in kinds]
        finally:
            client.close()
    short = [s for s in short if s]
    for line in short:
        print(f"experiment: {line}", file=sys.stderr, flush=True)
    codes = runner.exit_codes
    bad = {n: c for n, c in codes.items() if c not in (0, None)}
    if bad:
        print(f"experiment: nodes stopped uncleanly: {bad}", file=sys.stderr)
    from tentacle_policy.analysis import analyze_bags, format_tables

    result = analyze_bags([bag], out)
    print(format_tables(result), flush=True)
    written = [result["report"], *(out / f for f in ("table1.csv", "table2.csv", "episodes.csv")), *result["plots"]]
    print(f"experiment: {time.monotonic() - t0:.0f} s; bag {bag}; wrote "
          + ", ".join(str(p) for p in written if Path(p).is_file()), flush=True)
    return 1 if bad or short else 0


def run_mode(client: EpisodeClient, kind: str, args, alive, t0: float) -> str:
    """Run ``args.episodes`` complete episodes of one mode, re-running aborted ones up to
    ``args.max_reruns`` times; returns '' when they completed, else why not (one line)."""
    done, reruns, reasons = 0, 0, {}
    while done < args.episodes:
        n = args.episodes - done
        first = client.start(kind == "closed", n, alive, excitation=kind == "excitation")
        for i in range(n):
            end = client.wait_end(first + i, alive, timeout=args.episode_timeout)
            ok = is_result(end.outcome, end.steps, end.horizon)
            done += ok
            if not ok:
                reasons[end.reason or "no reason given"] = reasons.get(end.reason or "no reason given", 0) + 1
            print(f"experiment: {kind} episode {end.id}{' (re-run)' if reruns else ''}: {describe_end(end)}; "
                  f"{done} of {args.episodes} complete ({time.monotonic() - t0:.0f} s)", flush=True)
        missing = args.episodes - done
        if missing and reruns + missing > args.max_reruns:
            why = "; ".join(f"{c} × {r}" for r, c in reasons.items())
            return (f"only {done} of {args.episodes} {kind} episodes completed ({reruns} re-runs, at most "
                    f"{args.max_reruns}); aborted: {why}")
        if missing:
            reruns += missing
            print(f"experiment: re-running {missing} aborted {kind} episode(s) ({reruns} of at most "
                  f"{args.max_reruns} re-runs)", flush=True)
    return ""


def run_seeds(args) -> int:
    """The experiment once per seed (a new build and camera noise each, one graph at a time), then
    Table I over builds, in ``seeds_report.md`` / ``seeds.json`` of the run directory.

    The build is the unit of replication (episodes on one build differ only by camera noise),
    so a run is one build's mean final distance: per policy and mode, the mean and IQM over the
    builds with 95 % percentile bootstrap intervals over the builds (tentacle_model.stats);
    success rates count every complete episode (aborted ones are no result)."""
    import copy
    import csv
    import json
    import math

    from tentacle_model.stats import SUCCESS_MM, parse_seeds, summarize

    seeds = parse_seeds(args.seeds)
    root = Path(args.out or user_output_dir("runs") / "experiment" / f"seeds_{args.seeds}").resolve()
    codes, groups, t0 = [], {}, time.monotonic()
    for s in seeds:
        one = copy.copy(args)
        one.seed, one.seeds, one.out = s, None, str(root / f"seed{s}")
        if (root / f"seed{s}" / "episodes.csv").exists():  # a finished seed is reused, as in the co-design sweeps
            print(f"experiment: seed {s} finished earlier, reusing {one.out}", flush=True)
            codes.append(0)
        else:
            codes.append(run(one))
        with open(root / f"seed{s}" / "episodes.csv", newline="") as fh:
            for row in csv.DictReader(fh):
                if row["complete"] == "True" and row["mode"] != "excitation" and \
                        math.isfinite(float(row["final_distance_mm"])):
                    groups.setdefault((row["policy"], row["mode"]), {}).setdefault(f"build {s}", []).append(
                        float(row["final_distance_mm"]))
    table = {}
    for (p, m), by_build in sorted(groups.items()):
        episodes = np.concatenate([np.asarray(v) for v in by_build.values()])
        row = summarize({"builds": [float(np.mean(v)) for v in by_build.values()]})
        row.update({f"within_{t:g}mm": float(np.mean(episodes <= t)) for t in SUCCESS_MM}, episodes=int(episodes.size))
        table[f"{p} {m}"] = row
    wall = time.monotonic() - t0
    lines = [f"# Table I over seeds {args.seeds} ({len(seeds)} builds), {args.graph} graph", "",
             f"{args.episodes} episodes per mode and build; wall {wall / 60:.1f} min. Final distance to the goal, mm. "
             "A run is one build's mean over its episodes (the build is what a seed changes); intervals: 95 % "
             "percentile bootstrap over the builds (scipy.stats.bootstrap); success rates over all episodes.", "",
             "| policy, mode | builds | episodes | mean [95 % CI] | IQM [95 % CI] | median | "
             + " | ".join(f"≤ {t:g} mm" for t in SUCCESS_MM) + " |",
             "|---|---:|---:|---|---|---:|" + "---:|" * len(SUCCESS_MM)]
    for k, v in table.items():
        lines.append(f"| {k} | {v['runs']} | {v['episodes']} | {v['mean_mm']:.2f} [{v['mean_ci_mm'][0]:.2f}, {v['mean_ci_mm'][1]:.2f}] | "
                     f"{v['iqm_mm']:.2f} [{v['iqm_ci_mm'][0]:.2f}, {v['iqm_ci_mm'][1]:.2f}] | {v['median_mm']:.2f} | "
                     + " | ".join(f"{100 * v[f'within_{t:g}mm']:.0f} %" for t in SUCCESS_MM) + " |")
    lines += ["", "Paper (one rig, 20 episodes per mode): pulley-radii stage open 13.27 ± 7.28, closed "
              "6.30 ± 2.87 mm.", ""]
    (root / "seeds_report.md").write_text("\n".join(lines))
    (root / "seeds.json").write_text(json.dumps({"seeds": seeds, "wall_seconds": wall, "table": table,
                                                  "by_build": {f"{p} {m}": g for (p, m), g in groups.items()}},
                                                 indent=1))
    print("\n".join(lines), flush=True)
    return max(codes)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tentacle-experiment", description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", default="e2_stage1_rig", help="artifact directory or name (config/policies)")
    ap.add_argument("--episodes", type=int, default=20, help="episodes per mode (default 20, the paper's)")
    ap.add_argument("--graph", default="emulated", choices=sorted(GRAPHS))
    ap.add_argument("--seed", type=int, default=0, help="seeds the build's fabrication errors and the camera noise")
    ap.add_argument("--seeds", metavar="A-B", help="run once per seed (a new build each) into OUT/seedS, then "
                    "Table I over builds with intervals (seeds_report.md)")
    ap.add_argument("--out", help="run directory (default runs/experiment/<policy>_<graph>_seed<S>_<UTC> "
                                  "of the working directory)")
    ap.add_argument("--bags", help="where the bag goes (default bags/ of the working directory)")
    ap.add_argument("--physical-chain", default=DEFAULT_PHYSICAL_CHAIN,
                    help="non-idealities of the emulated chain ('' = the ideal model)")
    ap.add_argument("--param", action="append", default=[], metavar="NODE.NAME:=VALUE",
                    help="override a node parameter, e.g. policy_node.settle_time_s:=0.2")
    ap.add_argument("--build-file", metavar="BUILD.yaml",
                    help="emulated: the robot as built (a run directory's build.yaml) instead of a new seeded build")
    ap.add_argument("--excitation", action="store_true",
                    help="run the design's excitation sequence (tentacle_policy.excitation) instead of the policy, "
                         "for `identify`; --episodes excitation runs")
    ap.add_argument("--max-reruns", type=int, default=MAX_RERUNS,
                    help=f"re-runs of aborted episodes per mode before giving up (default {MAX_RERUNS})")
    ap.add_argument("--episode-timeout", type=float, default=180.0, help="s to wait for one episode")
    ap.add_argument("--verbose", action="store_true", help="stream every node's log lines")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error(f"--episodes: must be >= 1, got {args.episodes}")
    if args.seed < 0:
        ap.error(f"--seed: must be >= 0, got {args.seed}")
    if args.max_reruns < 0:
        ap.error(f"--max-reruns: must be >= 0, got {args.max_reruns}")
    try:
        return run_seeds(args) if args.seeds else run(args)
    except (ArtifactError, GraphError, InputNotFoundError) as exc:
        print(f"tentacle-experiment: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # e.g. --seeds
        print(f"tentacle-experiment: {exc}", file=sys.stderr)
        return 2
    except (RuntimeError, RunnerError, TimeoutError) as exc:
        print(f"tentacle-experiment: failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:  # the runner's StopRequested names the signal; Ctrl-C before it: SIGINT
        signum = getattr(exc, "signum", signal.SIGINT)
        print(f"tentacle-experiment: {signal.Signals(signum).name} received; the graph was stopped", file=sys.stderr)
        return 128 + signum


if __name__ == "__main__":
    sys.exit(main())
