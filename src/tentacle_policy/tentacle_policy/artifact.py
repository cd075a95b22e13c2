"""An exported policy (``policy.json`` + ``policy.pt``, format 2) as a checked, runnable object.

``PolicyArtifact.load(path_or_name)`` reads the directory that ``tentacle-codesign export``
writes, validates every field it uses (a bad one raises :class:`ArtifactError` naming the
field and the rule) and gives the three things a rig needs:

- :meth:`~PolicyArtifact.observe`: the policy's observation (obs_dim,) from measured states
  in the artifact's layout (θ_J rad, θ_A rad, x_ee m, [x_goal m]);
- :meth:`~PolicyArtifact.act`: the winch command θ_A,cmd (M,) rad for an observation, the
  artifact's action rule applied (``increment``: θ_A + max_step · a, ``absolute``: the
  winch range mapped from [-1, 1]) and clipped to its winch limits; never non-finite;
- :meth:`~PolicyArtifact.rollout_model`: the policy rolled out on the exact model of a
  design from the start state, for open-loop execution (the command sequence) and as the
  reference of the replay analysis.

This is the only module of the policy side that imports torch (lazily, in :meth:`load`),
and nothing here imports tentacle_codesign: the artifact is the interface.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import warnings
from pathlib import Path

import numpy as np

from tentacle_model import DesignError, TendonDesign, end_effector, solve
from tentacle_model.checks import check_number
from tentacle_model.paths import (POLICIES, POLICY_FILE, POLICY_FORMAT, POLICY_WEIGHTS_FILE, InputNotFoundError,
                                  input_candidates, resolve_input)

FORMAT = POLICY_FORMAT  # the format id the exporter writes (one definition, in tentacle_model.paths)
OBSERVATION_PARTS = ("joint_angles", "winch_angles", "end_effector", "goal")
ACTION_MODES = ("increment", "absolute")


class ArtifactError(ValueError):
    """A policy artifact that cannot be used; the message names the file, the field and the rule."""


def resolve_policy(value: str) -> Path:
    """The artifact directory named by ``value``: a directory holding ``policy.json``, or a
    policy name, looked up by :func:`tentacle_model.paths.resolve_input` (working directory,
    then the ``tentacle_policy`` share; a bare name also under ``config/policies`` of each)."""
    try:
        return resolve_input(value, *POLICIES, field="policy",
                             accept=lambda d: (d / POLICY_FILE).is_file())
    except InputNotFoundError:
        looked = ", ".join(map(str, input_candidates(value, *POLICIES)))
        raise ArtifactError(f"policy: {value!r} is neither a directory holding {POLICY_FILE} nor a policy "
                            f"name (looked in {looked})") from None


@dataclasses.dataclass(frozen=True)
class ObservationPart:
    name: str
    start: int
    size: int


GOAL_REGION_SLACK_M = 1e-9  # m: a goal on the region's rim, written in decimal, is inside


def _field(meta: dict, dotted: str, source: Path):
    node = meta
    for key in dotted.split("."):
        if not isinstance(node, dict) or key not in node:
            raise ArtifactError(f"{source}: field {dotted} is missing")
        node = node[key]
    return node


def _number(meta, dotted, source, kind=float, **rule):
    return check_number(f"{source}: field {dotted}", _field(meta, dotted, source), kind, error=ArtifactError, **rule)


class PolicyArtifact:
    """A loaded policy; build it with :meth:`load`.

    Attributes:
        name: the artifact's name. directory: where it was loaded from.
        design: the design it was trained for (TendonDesign, inline in policy.json).
        policy_digest: SHA-256 (hex) of ``policy.pt``; ``policy_id`` = ``name@digest[:12]``.
        horizon: control steps per episode. action_mode, max_step (rad), winch_limits (M, 2) rad.
        start_winch_angles: (M,) rad, θ_A at the start of every episode.
        goal: (2,) m for a single-goal policy, else None; goal_region: (centre (2,), radius) m or None.
        evaluation_goals: (K, 2) m of a multi-goal policy's evaluation, or None.
    """

    def __init__(self, directory: Path, meta: dict, module, policy_digest: str):
        src = directory / POLICY_FILE
        self.directory, self.meta, self._module = directory, meta, module
        if meta.get("format") != FORMAT:
            raise ArtifactError(f"{src}: field format must be {FORMAT!r} (re-export the policy, or "
                                f"tentacle_codesign.export.upgrade_metadata for format 1), got {meta.get('format')!r}")
        self.name = str(_field(meta, "name", src))
        try:
            self.design = TendonDesign.from_dict(_field(meta, "design.fields", src))
        except DesignError as exc:
            raise ArtifactError(f"{src}: field design.fields: {exc}") from None
        digest = _field(meta, "design.digest", src)
        if digest != self.design.digest():
            raise ArtifactError(f"{src}: field design.digest {digest!r} is not the digest of design.fields "
                                f"({self.design.digest()}); the file was edited or is corrupt")
        m, n = self.design.num_winches, self.design.num_joints
        self.parts = self._layout(_field(meta, "observation", src), src, n, m)
        self.obs_dim = sum(p.size for p in self.parts)
        shape = _field(meta, "input.shape", src)
        if not (isinstance(shape, list) and len(shape) == 2 and shape[1] == self.obs_dim):
            raise ArtifactError(f"{src}: field input.shape must be ['B', {self.obs_dim}] (the observation layout), "
                                f"got {shape!r}")
        self.multi_goal = any(p.name == "goal" for p in self.parts)
        self.action_mode = _field(meta, "action.mode", src)
        if self.action_mode not in ACTION_MODES:
            raise ArtifactError(f"{src}: field action.mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        if _field(meta, "action.size", src) != m:
            raise ArtifactError(f"{src}: field action.size must be {m} (the design's winches), "
                                f"got {meta['action']['size']!r}")
        self.max_step = _number(meta, "action.max_step_rad", src, positive=True, unit="rad")
        limits = np.asarray(_field(meta, "action.winch_limits_rad", src), dtype=float)
        if limits.shape != (m, 2) or not np.all(np.isfinite(limits)) or not np.all(limits[:, 0] < limits[:, 1]):
            raise ArtifactError(f"{src}: field action.winch_limits_rad must be {m} finite [lower < upper] pairs, "
                                f"got {limits.tolist()}")
        # The design's own limits bound every command too: never more than the hardware allows.
        self.winch_limits = np.stack([np.maximum(limits[:, 0], self.design.winch_limits[:, 0]),
                                      np.minimum(limits[:, 1], self.design.winch_limits[:, 1])], -1)
        self.horizon = _number(meta, "distance.horizon", src, int, minimum=1, unit="control steps")
        start = np.asarray(_field(meta, "start_state.winch_angles_rad", src), dtype=float)
        if start.shape != (m,) or not np.all(np.isfinite(start)):
            raise ArtifactError(f"{src}: field start_state.winch_angles_rad must be {m} finite angles, got {start.tolist()}")
        self.start_winch_angles = np.clip(start, self.winch_limits[:, 0], self.winch_limits[:, 1])
        goal = _field(meta, "goal_base_frame_m", src)
        region = _field(meta, "goal_region_base_frame_m", src)
        self.goal = self._point(goal, "goal_base_frame_m", src) if goal is not None else None
        self.goal_region = None
        if region is not None:
            centre = self._point(_field(meta, "goal_region_base_frame_m.center", src),
                                 "goal_region_base_frame_m.center", src)
            radius = _number(meta, "goal_region_base_frame_m.radius", src, minimum=0, unit="m")
            self.goal_region = (centre, radius)
        if (self.goal is None) == (self.goal_region is None) or self.multi_goal != (self.goal_region is not None):
            raise ArtifactError(f"{src}: fields goal_base_frame_m / goal_region_base_frame_m: a single-goal policy "
                                f"has a goal and no goal in its observation, a multi-goal one a region and the goal "
                                f"observed")
        goals = meta.get("evaluation_goals_m")
        self.evaluation_goals = None if goals is None else self._points(goals, "evaluation_goals_m", src)
        self.success_radius = _number(meta, "distance.success_radius_m", src, positive=True, unit="m")
        self.policy_digest = policy_digest
        self.policy_id = f"{self.name}@{policy_digest[:12]}"

    @staticmethod
    def _points(value, field, src) -> np.ndarray:
        try:
            p = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            p = None
        if p is None or p.ndim != 2 or p.shape[1] != 2 or len(p) == 0 or not np.all(np.isfinite(p)):
            raise ArtifactError(f"{src}: field {field} must be a non-empty list of finite [x, y] in m, "
                                f"got {str(value)[:80]}")
        return p

    @staticmethod
    def _point(value, field, src) -> np.ndarray:
        p = np.asarray(value, dtype=float) if isinstance(value, list) else None
        if p is None or p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ArtifactError(f"{src}: field {field} must be a finite (x, y) in m, got {value!r}")
        return p

    @staticmethod
    def _layout(entries, src, n, m) -> tuple[ObservationPart, ...]:
        sizes = {"joint_angles": n, "winch_angles": m, "end_effector": 2, "goal": 2}
        if not isinstance(entries, list) or not entries:
            raise ArtifactError(f"{src}: field observation must be a list of parts")
        parts, at = [], 0
        for k, e in enumerate(entries):
            name = e.get("name") if isinstance(e, dict) else None
            if name not in OBSERVATION_PARTS:
                raise ArtifactError(f"{src}: field observation[{k}].name must be one of {OBSERVATION_PARTS}, got {name!r}")
            if e.get("start") != at or e.get("size") != sizes[name]:
                raise ArtifactError(f"{src}: field observation[{k}] ({name}) must start at {at} with size "
                                    f"{sizes[name]}, got start {e.get('start')!r} size {e.get('size')!r}")
            parts.append(ObservationPart(name, at, sizes[name]))
            at += sizes[name]
        if [p.name for p in parts][:3] != ["joint_angles", "winch_angles", "end_effector"]:
            raise ArtifactError(f"{src}: field observation must begin joint_angles, winch_angles, end_effector")
        return tuple(parts)

    # -- loading ------------------------------------------------------------------------
    @classmethod
    def load(cls, path_or_name: str | Path, threads: int = 1) -> "PolicyArtifact":
        """Load and check an artifact (a directory, or a name: :func:`resolve_policy`).

        ``threads``: torch intra-op threads (1: a step is a tiny MLP; more threads only add
        hand-off latency). Raises ArtifactError.
        """
        directory = resolve_policy(str(path_or_name))
        src = directory / POLICY_FILE
        try:
            meta = json.loads(src.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ArtifactError(f"{src}: not readable as JSON: {exc}") from None
        if not isinstance(meta, dict):
            raise ArtifactError(f"{src}: must hold a JSON object")
        pt = directory / str(meta.get("policy_file", POLICY_WEIGHTS_FILE))
        try:
            blob = pt.read_bytes()
        except OSError as exc:
            raise ArtifactError(f"{src}: field policy_file: cannot read {pt}: {exc}") from None
        import torch  # the one torch import of the policy side

        torch.set_num_threads(int(threads))
        try:
            with warnings.catch_warnings():  # TorchScript is the export format; torch 2.x calls it legacy
                warnings.simplefilter("ignore", FutureWarning)
                module = torch.jit.load(str(pt), map_location="cpu").eval()
        except (RuntimeError, ValueError) as exc:
            raise ArtifactError(f"{src}: field policy_file: {pt} is not a TorchScript policy: {exc}") from None
        artifact = cls(directory, meta, module, hashlib.sha256(blob).hexdigest())
        probe = artifact._forward(np.zeros(artifact.obs_dim))
        if probe.shape != (artifact.design.num_winches,):
            raise ArtifactError(f"{src}: field policy_file: {pt} maps ({artifact.obs_dim},) observations to shape "
                                f"{probe.shape}, not ({artifact.design.num_winches},) actions")
        return artifact

    # -- running ------------------------------------------------------------------------
    def observe(self, state) -> np.ndarray:
        """Observation (obs_dim,) float64 from a state mapping with ``joint_angles`` (N,) rad,
        ``winch_angles`` (M,) rad (measured, i.e. effective), ``end_effector`` (2,) m and, for a
        multi-goal policy, ``goal`` (2,) m, all in frame base. Raises ValueError naming a
        part that is missing, of the wrong size or not finite."""
        obs = np.empty(self.obs_dim)
        for p in self.parts:
            if p.name not in state or state[p.name] is None:
                raise ValueError(f"observation: {p.name} is missing")
            v = np.asarray(state[p.name], dtype=float).reshape(-1)
            if v.size < p.size:
                raise ValueError(f"observation: {p.name} needs {p.size} values, got {v.size}")
            v = v[:p.size]
            if not np.all(np.isfinite(v)):
                raise ValueError(f"observation: {p.name} is not finite ({v.tolist()})")
            obs[p.start:p.start + p.size] = v
        return obs

    def _forward(self, obs: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            a = self._module(torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float64))[None])
        return a[0].double().numpy()

    def action(self, obs: np.ndarray) -> np.ndarray:
        """The policy's raw action (M,) in [-1, 1] for an observation (obs_dim,)."""
        obs = np.asarray(obs, dtype=float)
        if obs.shape != (self.obs_dim,):
            raise ValueError(f"observation: shape must be ({self.obs_dim},), got {obs.shape}")
        return self._forward(obs)

    def command(self, winch_angles, action) -> np.ndarray:
        """θ_A,cmd (M,) rad for an action (M,) from the winch angles θ_A (M,) rad (the rule of
        ``action.mode``), clipped to the winch limits. Raises ValueError if not finite."""
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        lo, hi = self.winch_limits[:, 0], self.winch_limits[:, 1]
        if self.action_mode == "increment":
            cmd = np.asarray(winch_angles, dtype=float) + self.max_step * a
        else:
            cmd = lo + 0.5 * (a + 1.0) * (hi - lo)
        return self.checked(cmd)

    def checked(self, command) -> np.ndarray:
        """A winch command (M,) rad made safe to send: clipped to the winch limits. Raises
        ValueError when it has the wrong size or is not finite (NaN/inf never reach a motor)."""
        cmd = np.asarray(command, dtype=float)
        if cmd.shape != (self.design.num_winches,) or not np.all(np.isfinite(cmd)):
            raise ValueError(f"winch command {cmd.tolist()} must be {self.design.num_winches} finite angles: "
                             f"the policy or its input produced NaN/inf")
        return np.clip(cmd, self.winch_limits[:, 0], self.winch_limits[:, 1])

    def act(self, obs: np.ndarray) -> np.ndarray:
        """θ_A,cmd (M,) rad for an observation (obs_dim,): :meth:`action` then :meth:`command`
        from the observation's own winch angles."""
        w = next(p for p in self.parts if p.name == "winch_angles")
        return self.command(np.asarray(obs, dtype=float)[w.start:w.start + w.size], self.action(obs))

    def rollout_model(self, design: TendonDesign | None = None, goal=None, start=None) -> dict:
        """The policy on the exact model of ``design`` (default: its own) from ``start``
        (M,) rad (default the start state) for ``horizon`` steps.

        Returns ``commands`` (T, M) rad (what open loop sends, step by step),
        ``winch_angles`` (T + 1, M) rad (effective), ``joint_angles`` (T + 1, N) rad,
        ``end_effector`` (T + 1, 2) m and ``final_distance`` m (to ``goal``, default the
        policy's; required for a multi-goal policy).
        """
        design = self.design if design is None else design
        goal = self._goal(goal)
        wa = self.start_winch_angles if start is None else np.asarray(start, dtype=float)
        eq = solve(design, wa)
        wa, th = np.asarray(eq.effective_winch_angles), np.asarray(eq.joint_angles)
        ee = end_effector(th, design.link_lengths)
        cmds, was, ths, ees = [], [wa], [th], [ee]
        for _ in range(self.horizon):
            cmd = self.act(self.observe({"joint_angles": th, "winch_angles": wa, "end_effector": ee, "goal": goal}))
            eq = solve(design, cmd)
            wa, th = np.asarray(eq.effective_winch_angles), np.asarray(eq.joint_angles)
            ee = end_effector(th, design.link_lengths)
            cmds.append(cmd), was.append(wa), ths.append(th), ees.append(ee)
        return {"commands": np.array(cmds), "winch_angles": np.array(was), "joint_angles": np.array(ths),
                "end_effector": np.array(ees), "final_distance": float(np.linalg.norm(ees[-1] - goal))}

    def _goal(self, goal) -> np.ndarray:
        if goal is None:
            if self.goal is None:
                raise ValueError(f"goal: policy {self.name} is multi-goal; give a goal (x, y) in m")
            return self.goal
        g = np.asarray(goal, dtype=float).reshape(-1)[:2]
        if g.shape != (2,) or not np.all(np.isfinite(g)):
            raise ValueError(f"goal: must be a finite (x, y) in m, got {goal!r}")
        return g

    def check_goal(self, goal) -> str | None:
        """Why ``goal`` (2,) m cannot be asked of this policy, or None. A single-goal policy
        does not observe the goal, so it can only be asked for its own; a multi-goal one was
        trained on the goals of its region (a disk in frame base), and outside it its commands
        mean nothing (they may sweep the winches across their range)."""
        g = self._goal(goal)
        if self.goal is not None and np.linalg.norm(g - self.goal) > 1e-6:
            return (f"goal: policy {self.name} was trained for the single goal ({self.goal[0]:g}, {self.goal[1]:g}) m "
                    f"and does not observe the goal; ({g[0]:g}, {g[1]:g}) cannot be asked of it")
        if self.goal_region is not None:
            (cx, cy), radius = self.goal_region
            off = float(np.hypot(g[0] - cx, g[1] - cy))
            if off > radius + GOAL_REGION_SLACK_M:
                return (f"goal: ({g[0]:g}, {g[1]:g}) m is {off * 1e3:.1f} mm from the centre ({cx:g}, {cy:g}) m of "
                        f"policy {self.name}'s goal region, whose radius is {radius * 1e3:g} mm")
        return None
