"""The emulated rig's physical chain in a process of its own, for the bus emulator.

A step of :class:`~tentacle_sim.physical_chain.PhysicalChain` is milliseconds of numpy
(up to ~0.1 s on a large jump), and in the emulator's process it holds the GIL from the bus
thread, whose replies are timed to the wire: the driver then sees servos miss their read
deadline (3 in a row: "not answering"). So the chain runs in a child process and the
emulator only exchanges a line per step with it:

    parent -> child: ``<stamp_ns> <θ_A,1> ... <θ_A,M>``            (rad, shaft angles)
    child -> parent: ``<stamp_ns> <θ_J,1> ... <θ_J,N> <τ_1> ... <τ_M>``  (rad, N m)

one request at a time (the child is never more than one step behind the servos). Floats
are written with ``repr``, so nothing is rounded on the way.

``python -m tentacle_sim.chain_process BUILD.yaml CHAIN.yaml`` is the child.
"""
from __future__ import annotations

import os
import select
import subprocess
import sys

import numpy as np


class ChainProcess:
    """A :class:`PhysicalChain` of ``build_file`` with the non-idealities of ``chain_file``,
    stepped in a child process (see the module docstring)."""

    def __init__(self, build_file: str, chain_file: str, num_joints: int, num_winches: int):
        self.args = [sys.executable, "-m", "tentacle_sim.chain_process", str(build_file), str(chain_file)]
        self.n, self.m = num_joints, num_winches
        self.restarts = 0
        self._start()

    def _start(self) -> None:
        self.proc = subprocess.Popen(self.args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                     bufsize=1, env=os.environ.copy())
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
        self.proc.stdin.write(" ".join([str(int(stamp_ns))] + [repr(float(a)) for a in winch_angles]) + "\n")
        self.proc.stdin.flush()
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
        if self.alive:
            self.proc.stdin.close()
            try:
                self.proc.wait(2)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def main(argv=None) -> int:
    from tentacle_model import TendonDesign

    from .physical_chain import NonIdealities, PhysicalChain

    build_file, chain_file = (argv or sys.argv[1:])[:2]
    chain = PhysicalChain(TendonDesign.from_yaml(build_file), NonIdealities.from_yaml(chain_file))
    for line in sys.stdin:
        values = line.split()
        state = chain.step(np.array([float(v) for v in values[1:]]))
        out = [values[0]] + [repr(float(x)) for x in (*state.joint_angles, *state.winch_torque)]
        sys.stdout.write(" ".join(out) + "\n")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
