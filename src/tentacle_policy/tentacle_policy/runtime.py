"""The policy node's core without ROS: step timing, input checks and the episode state machine.

One episode (paper Sec. IV-B): the winches return to the start state and settle (homing),
then ``horizon`` control steps, each one command followed by a wait for the step to end,
then the final distance ‖x_ee − x_goal‖ from the measured end effector. The policy was
trained quasi-statically (one equilibrium per step), so on hardware a step must last until
the winches have arrived and the chain has settled:

- fixed timing (``step_period_s`` > 0): a step lasts that long, one tick of a timer at that
  period (the sim node, where the chain settles within one of its ticks);
- the settle rule (``step_period_s`` = 0, the rig's default): a step ends once, for
  ``settle_time_s``, every winch has been within ``winch_tolerance_rad`` of its command or
  still (a stalled winch never arrives), and every joint still (spread ≤
  ``still_tolerance_rad``), or after ``settle_timeout_s`` (counted); the return to the start
  state may take ``homing_timeout_s``, then the episode is aborted.

Closed loop, each step's command comes from the latest measured states; open loop, it is
the next command of the policy's rollout on its own model (the paper's open loop: feedback
ignored). In both modes a stale input (older than ``max_input_age_s``) holds the episode
(no new command) and aborts it after ``stale_timeout_s``; a non-finite input aborts at once.
Every command goes through :meth:`PolicyArtifact.command`, so it is finite and inside the
winch limits; any error of the policy module (a NaN, a wrong shape, an exception of any
type, in its open-loop rollout or at a step) aborts the episode with the error as its
reason, and the winches hold the last command. All times are seconds on one clock (the
node's).

Outcomes: ``reached`` and ``timeout`` (not within ``reach_tolerance_m``) end an episode that
ran all its steps; everything that stops it earlier is ``aborted``, the wall-time budget
``episode_timeout_s`` included: an aborted episode is a record of why, never a result.
"""
from __future__ import annotations

import dataclasses
import math
from collections import deque

import numpy as np
from tentacle_interfaces.contract import OUTCOME_ABORTED, OUTCOME_NAMES, OUTCOME_REACHED, OUTCOME_TIMEOUT
from tentacle_model.checks import check_number

from .artifact import PolicyArtifact

# How an episode ends: the names of the episode message's outcomes (the contract's)
REACHED = OUTCOME_NAMES[OUTCOME_REACHED]
TIMEOUT = OUTCOME_NAMES[OUTCOME_TIMEOUT]
ABORTED = OUTCOME_NAMES[OUTCOME_ABORTED]
TIMER_JITTER_S = 0.002  # how early an rclpy timer tick may come on a loaded machine


def _policy_error(where: str, exc: Exception) -> str:
    """The abort reason for an error of the policy (its type named: a torch.jit.Error says so)."""
    text = str(exc).strip().splitlines()
    return f"the policy failed at {where}: {type(exc).__name__}: {text[-1] if text else 'no message'}"


@dataclasses.dataclass(frozen=True)
class StepTiming:
    """When a control step ends (see the module docstring). Units: s and rad."""

    step_period_s: float = 0.0
    settle_time_s: float = 0.15  # ≥ 4 camera frames at 30 Hz
    winch_tolerance_rad: float = 0.02  # XM430 resolution 0.0015 rad; profile-following error
    still_tolerance_rad: float = 0.004  # above the camera's joint noise (p95 0.002 rad)
    settle_timeout_s: float = 3.0  # a 0.5 rad step at 3 rad/s takes ~0.3 s: 10× margin
    # the return to the start state may cross the winches' whole range: 4π rad at the rig's
    # 3 rad/s profile velocity is 4.2 s, before the chain settles; with margin for a busy host
    homing_timeout_s: float = 10.0

    def check(self) -> None:
        for f in dataclasses.fields(self):
            # step_period_s 0: a step ends when the chain has settled, not on a clock
            check_number(f.name, getattr(self, f.name), minimum=0 if f.name == "step_period_s" else None,
                         positive=f.name != "step_period_s", unit="s" if f.name.endswith("_s") else "rad")


class Settle:
    """Decides when a step has ended, from the winch and joint samples since its command."""

    def __init__(self, timing: StepTiming):
        self.timing = timing
        self.command = None
        self.since = -math.inf
        self._winch: deque = deque()
        self._joint: deque = deque()

    def restart(self, command: np.ndarray, now: float) -> None:
        self.command, self.since = np.asarray(command, float), now
        self._winch.clear()
        self._joint.clear()

    def add(self, which: str, now: float, values: np.ndarray) -> None:
        q = self._winch if which == "winch" else self._joint
        q.append((now, np.asarray(values, float)))
        horizon = now - self.timing.settle_time_s - 1.0
        while q and q[0][0] < horizon:
            q.popleft()

    def _window(self, q, now):
        start = max(self.since, now - self.timing.settle_time_s)
        return np.array([v for t, v in q if t >= start])

    def ended(self, now: float, timeout: float | None = None) -> tuple[bool, bool]:
        """(the step has ended, it ended by timeout); ``timeout`` s replaces settle_timeout_s."""
        t = self.timing
        elapsed = now - self.since
        if t.step_period_s > 0:
            # Up to 2 ms (a quarter period at most) of slack: the node's timer ticks at the step
            # period, and a tick that comes a little early must not push the step to the next one.
            return elapsed >= t.step_period_s - min(0.25 * t.step_period_s, TIMER_JITTER_S), False
        if elapsed >= (t.settle_timeout_s if timeout is None else timeout):
            return True, True
        if elapsed < t.settle_time_s:
            return False, False
        w, j = self._window(self._winch, now), self._window(self._joint, now)
        if len(w) < 2 or len(j) < 2:
            return False, False
        arrived = np.abs(w - self.command).max(0) <= t.winch_tolerance_rad
        still_w = np.ptp(w, 0) <= t.still_tolerance_rad
        still_j = np.ptp(j, 0) <= t.still_tolerance_rad
        return bool(np.all(arrived | still_w) and np.all(still_j)), False


@dataclasses.dataclass
class Inputs:
    """The latest measured states: values and when they were taken (s, node clock)."""

    joint_angles: np.ndarray | None = None
    winch_angles: np.ndarray | None = None
    end_effector: np.ndarray | None = None
    joint_time: float = -math.inf
    winch_time: float = -math.inf
    ee_time: float = -math.inf

    def ages(self, now: float) -> dict:
        return {"joint_states": now - self.joint_time, "winch_states": now - self.winch_time,
                "end_effector": now - self.ee_time}


@dataclasses.dataclass
class Output:
    """What the node must do after a tick: publish ``command`` (M,) rad, and/or report the
    start (``started``) or the end (``ended``: outcome, final distance m, reason) of an episode."""

    command: np.ndarray | None = None
    started: bool = False
    ended: tuple | None = None


class Episode:
    """One episode of a policy, driven by :meth:`tick` (see the module docstring).

    Args:
        artifact: the policy. goal: (2,) m. closed_loop: closed or open loop.
        plan: (K, M) winch commands, rad, to drive instead of the policy's open-loop rollout
            (e.g. :func:`tentacle_policy.excitation.excitation_plan`; ``closed_loop`` must be
            False); the episode then has K steps.
        timing: step timing. max_input_age_s, stale_timeout_s, episode_timeout_s: s.
        reach_tolerance_m: the final distance that counts as reached, m.
        now: s, the start (homing begins).
    """

    def __init__(self, artifact: PolicyArtifact, goal, closed_loop: bool, timing: StepTiming,
                 max_input_age_s: float, stale_timeout_s: float, episode_timeout_s: float,
                 reach_tolerance_m: float, now: float, plan=None):
        if plan is not None and closed_loop:
            raise ValueError("plan: a given command plan is open loop; closed_loop must be False")
        self.artifact, self.goal, self.closed_loop = artifact, np.asarray(goal, float), closed_loop
        self.max_input_age_s, self.stale_timeout_s = max_input_age_s, stale_timeout_s
        self.episode_timeout_s, self.reach_tolerance_m = episode_timeout_s, reach_tolerance_m
        self.settle = Settle(timing)
        self.step = -1  # -1: homing; 0..horizon-1: the step whose command is in force
        self.started_at = None
        self.stale_since = None
        self.settle_timeouts = 0
        self.done = False
        self.last_command = artifact.start_winch_angles.copy()
        self.settle.restart(self.last_command, now)
        self._pending = Output(command=self.last_command.copy())
        self.plan, self._error = None, None  # closed loop: no plan, each step asks the policy
        if plan is not None:
            self.plan = np.asarray(plan, dtype=np.float64)
        elif not closed_loop:
            try:  # the policy module runs here (its whole rollout on its model): it may fail in any way
                self.plan = artifact.rollout_model(goal=self.goal)["commands"]
            except Exception as exc:  # noqa: BLE001 -- any error of the policy aborts, see the docstring
                self._error = _policy_error("its open-loop rollout", exc)
        self.horizon = artifact.horizon if self.plan is None else len(self.plan)

    @property
    def steps(self) -> int:
        """Control steps whose command was sent (0 while homing)."""
        return self.step + 1

    def feed(self, which: str, now: float, values) -> None:
        self.settle.add(which, now, values)

    def _finish(self, outcome: str, inputs: Inputs, reason: str) -> Output:
        self.done = True
        ee = inputs.end_effector
        dist = float(np.linalg.norm(ee - self.goal)) if ee is not None and np.all(np.isfinite(ee)) else math.nan
        return Output(ended=(outcome, dist, reason))

    def tick(self, now: float, inputs: Inputs, fault: str | None = None) -> Output:
        """Advance the episode; ``fault`` (a non-finite input, said in words) aborts it."""
        if self.done:
            return Output()
        if self._pending is not None:
            out, self._pending = self._pending, None
            return out
        if fault or self._error:
            return self._finish(ABORTED, inputs, fault or self._error)
        if self.started_at is not None and now - self.started_at > self.episode_timeout_s:
            return self._finish(ABORTED, inputs, f"episode_timeout_s ({self.episode_timeout_s:g} s) ran out at "
                                                 f"step {self.step + 1} of {self.horizon}")
        stale = [k for k, age in inputs.ages(now).items() if age > self.max_input_age_s]
        if stale:
            self.stale_since = now if self.stale_since is None else self.stale_since
            if now - self.stale_since > self.stale_timeout_s:
                return self._finish(ABORTED, inputs, f"inputs older than max_input_age_s "
                                                     f"({self.max_input_age_s:g} s) for {self.stale_timeout_s:g} s: "
                                                     f"{', '.join(stale)}")
            return Output()  # hold: no new command on stale data
        self.stale_since = None
        homing = self.step == -1
        ended, by_timeout = self.settle.ended(now, self.settle.timing.homing_timeout_s if homing else None)
        if not ended:
            return Output()
        if homing and by_timeout:
            return self._finish(ABORTED, inputs, f"the start state was not reached within homing_timeout_s "
                                                 f"({self.settle.timing.homing_timeout_s:g} s)")
        self.settle_timeouts += int(by_timeout)
        out = Output()
        if self.step == -1:
            self.started_at, out.started = now, True
        if self.step + 1 == self.horizon:
            dist_ok = np.linalg.norm(inputs.end_effector - self.goal) <= self.reach_tolerance_m
            return self._finish(REACHED if dist_ok else TIMEOUT, inputs,
                                f"{self.horizon} steps done" + ("" if dist_ok else ", goal not within "
                                                                         f"{self.reach_tolerance_m * 1e3:g} mm"))
        self.step += 1
        try:
            if self.closed_loop:
                obs = self.artifact.observe({"joint_angles": inputs.joint_angles, "winch_angles": inputs.winch_angles,
                                             "end_effector": inputs.end_effector, "goal": self.goal})
                command = self.artifact.act(obs)
            else:
                command = self.artifact.checked(self.plan[self.step])
        except Exception as exc:  # noqa: BLE001 -- never an unchecked command: abort and hold
            self.step -= 1  # its command was never sent
            out.ended = self._finish(ABORTED, inputs, _policy_error(f"step {self.step + 2}", exc)).ended
            return out
        self.last_command = command
        self.settle.restart(command, now)
        out.command = command
        return out
