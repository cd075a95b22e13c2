"""The emulated rig's true chain in a process of its own, for the bus emulator.

A servo answers in microseconds whatever the chain it pulls is doing, so no solver may run
beside the bus thread: there it holds the GIL from it, whose replies are timed to the wire,
and the driver sees servos miss their reply deadline ("not answering"). A step of :class:`~tentacle_sim.physical_chain.PhysicalChain` is milliseconds of
numpy (up to ~0.1 s on a large jump); even the ideal model's ``tentacle_model.solve`` is
stretched by a busy host. So the chain, ideal or physical, runs in a child process and the
emulator only exchanges a line per step with it:

    parent -> child: ``<stamp_ns> <θ_A,1> ... <θ_A,M>``            (rad, shaft angles)
    child -> parent: ``<stamp_ns> <θ_J,1> ... <θ_J,N> <τ_1> ... <τ_M>``  (rad, N m)

one request at a time (the child is never more than one step behind the servos). Floats
are written with ``repr``, so nothing is rounded on the way. τ is the winch torque of the
flexion tendon's tension, T R^A.

The child stops with its parent, silently (:mod:`tentacle_sim.child`).

``python -m tentacle_sim.chain_process BUILD.yaml CHAIN.yaml|'' PARENT_PID`` is the child
(CHAIN '' = the ideal model, ``tentacle_model.solve`` of the build).
"""
from __future__ import annotations

import select
import sys

import numpy as np

from . import child


class ChainProcess:
    """The true chain of ``build_file``, stepped in a child process (see the module docstring).

    Args:
        build_file: design YAML of the build.
        chain_file: non-idealities YAML of a :class:`PhysicalChain`; '' = the ideal model.
        num_joints, num_winches: N and M of the build.

    Start and restart it from the node's main thread (:mod:`tentacle_sim.child`).
    """

    def __init__(self, build_file: str, chain_file: str, num_joints: int, num_winches: int):
        self.args = (str(build_file), str(chain_file))
        self.n, self.m = num_joints, num_winches
        self.restarts = 0
        self._start()

    def _start(self) -> None:
        self.proc = child.start("tentacle_sim.chain_process", *self.args)
        self.busy = False

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def submit(self, stamp_ns: int, winch_angles) -> bool:
        """Ask for the chain at these shaft angles (M,) rad; False (nothing sent) while busy."""
        if self.busy:
            return False
        if not self.alive:  # a crashed child starts over from the straight chain
            self.restarts += 1
            self._start()
        try:
            self.proc.stdin.write(" ".join([str(int(stamp_ns))] + [repr(float(a)) for a in winch_angles]) + "\n")
            self.proc.stdin.flush()
        except BrokenPipeError:  # it died meanwhile: the next submit restarts it
            return False
        self.busy = True
        return True

    def poll(self, timeout: float = 0.0):
        """(stamp_ns, θ_J (N,) rad, winch torque (M,) N m) of the last request once solved, else None."""
        if not self.busy or not select.select([self.proc.stdout], [], [], timeout)[0]:
            return None
        line = self.proc.stdout.readline()
        self.busy = False
        if not line:
            return None  # the child died: the next submit restarts it
        values = line.split()
        data = np.array([float(v) for v in values[1:]])
        return int(values[0]), data[:self.n], data[self.n:self.n + self.m]

    def close(self) -> None:
        child.stop(self.proc)


def _ideal(build):
    from tentacle_model import solve

    def step(winch_angles):
        eq = solve(build, winch_angles)
        return eq.joint_angles, np.asarray(eq.tension, dtype=float) * build.winch_radii
    return step


def _physical(build, chain_file):
    from .physical_chain import NonIdealities, PhysicalChain

    chain = PhysicalChain(build, NonIdealities.from_yaml(chain_file))

    def step(winch_angles):
        state = chain.step(winch_angles)
        return state.joint_angles, state.winch_torque
    return step


def main(argv=None) -> int:
    build_file, chain_file, parent = (argv or sys.argv[1:])[:3]
    child.become_child(int(parent))
    from tentacle_model import TendonDesign

    build = TendonDesign.from_yaml(build_file)
    step = _physical(build, chain_file) if chain_file else _ideal(build)
    try:
        for line in sys.stdin:
            values = line.split()
            joints, torque = step(np.array([float(v) for v in values[1:]]))
            sys.stdout.write(" ".join([values[0]] + [repr(float(x)) for x in (*joints, *torque)]) + "\n")
            sys.stdout.flush()
    except BrokenPipeError:  # the parent went while it was answering
        child.quiet_stdout()
    return 0


if __name__ == "__main__":
    sys.exit(main())
