"""The emulated servo bus in a process of its own, for the bus emulator node.

A real servo answers in microseconds whatever the host is doing. In the node's process the
bus thread shares the GIL with rclpy, whose ``publish`` holds it while the middleware blocks:
330 ms measured (a ``true_joint_states`` publish while another node joined the graph on a busy
machine), long enough for every servo to miss its reply deadlines three cycles in a row at
once. So the :class:`~tentacle_sim.emulator.BusEmulator` runs here, beside nothing but this
pipe to the node, one request a line and one answer a line:

    child -> parent, once: ``port <path>`` (the pty is open and answered) | ``error <why>``
    ``shaft positions`` | ``shaft goals`` -> ``ok <ticks> ...``  (each servo's true shaft
        angle, or its goal, advanced to now, in the order of the IDs the bus was made with:
        wiring order, whatever IDs set-id gave the servos since)
    ``currents <A> ...`` -> ``ok``                            (the load, the same order)
    ``fault <command>`` -> ``ok <what was done>`` | ``error <why>``

It stops with the node, silently (:mod:`tentacle_sim.child`), and closes its pty as it goes,
as a bus whose power is cut.

``python -m tentacle_sim.bus_process SPEC_JSON PARENT_PID`` is the child (SPEC: the
emulator's arguments, :meth:`BusProcess.__init__`).
"""
from __future__ import annotations

import json
import sys

from . import child


class BusProcessError(ValueError):
    """The bus process did not start or ended; the node cannot go on without its servos.
    (A ValueError: the node's main prints it as one line and exits 1.)"""


class BusProcess:
    """A :class:`~tentacle_sim.emulator.BusEmulator` in a child process; ``port`` is its pty.

    Args are the emulator's (``positions``: shaft angle per ID, ticks); ``load``: Present
    Current follows :meth:`set_currents` (else it reads 0). Start it from the node's main thread.
    """

    def __init__(self, ids, model: str, baudrate: int, positions: dict, firmware_version: int,
                 load: bool, boot_time_s: float, seed: int):
        self.ids = [int(i) for i in ids]
        spec = {"ids": self.ids, "model": model, "baudrate": int(baudrate), "firmware_version": int(firmware_version),
                "positions": {str(k): float(v) for k, v in positions.items()}, "load": bool(load),
                "boot_time_s": float(boot_time_s), "seed": int(seed)}
        self.proc = child.start("tentacle_sim.bus_process", json.dumps(spec))
        verdict, _, rest = self.proc.stdout.readline().strip().partition(" ")
        if verdict != "port":
            child.stop(self.proc)
            raise BusProcessError(rest if verdict == "error" else
                                  f"bus process: did not start (exit code {self.proc.returncode})")
        self.port = rest

    def _ask(self, request: str) -> str:
        try:
            self.proc.stdin.write(request + "\n")
            self.proc.stdin.flush()
            answer = self.proc.stdout.readline()
        except (BrokenPipeError, ValueError):  # (ValueError: the pipe was closed by close())
            answer = ""
        if not answer:
            raise BusProcessError(f"bus process: ended (exit code {self.proc.poll()})")
        return answer.rstrip("\n")

    def shaft_ticks(self, goals: bool = False) -> dict:
        """{ID: true shaft angle (or its goal, ``goals``), ticks}, the servos advanced to now."""
        words = self._ask("shaft goals" if goals else "shaft positions").split()
        return {i: float(v) for i, v in zip(self.ids, words[1:])}

    def set_currents(self, currents: dict) -> None:
        """The servos' load, A per ID (signed in each servo's own sense)."""
        self._ask("currents " + " ".join(repr(float(currents[i])) for i in self.ids))

    def command(self, text: str) -> str:
        """A fault command (:data:`tentacle_sim.emulator.FAULT_COMMANDS`); ValueError naming the rule."""
        answer = self._ask("fault " + " ".join(text.split()))  # one line, whatever came in
        verdict, _, rest = answer.partition(" ")
        if verdict != "ok":
            raise ValueError(rest)
        return rest

    def close(self) -> None:
        child.stop(self.proc)


class _CurrentTable:
    """The bus's load model: the latest currents the node sent, whatever the positions."""

    def __init__(self, ids):
        self.table = {i: 0.0 for i in ids}

    def currents(self, _shaft_ticks):
        return self.table


def _answer(emu, ids, load, line: str) -> str:
    verb, _, rest = line.strip().partition(" ")
    if verb == "shaft":
        with emu.lock:
            emu.advance_now()
            # by unit, in wiring order: a servo whose ID was changed still winds its winch
            return "ok " + " ".join(repr(float(s.goal if rest == "goals" else s.position)) for s in emu.units)
    if verb == "currents":
        table = dict(zip(ids, (float(v) for v in rest.split())))
        if load is not None:
            with emu.lock:
                load.table = table
        return "ok"
    if verb == "fault":
        try:
            return "ok " + emu.command(rest)
        except ValueError as exc:
            return "error " + " ".join(str(exc).split())
    return f"error unknown request {verb!r}"


def main(argv=None) -> int:
    spec, parent = (argv or sys.argv[1:])[:2]
    child.become_child(int(parent))
    from .emulator import BusEmulator

    spec = json.loads(spec)
    ids = spec["ids"]
    load = _CurrentTable(ids) if spec["load"] else None
    try:
        emu = BusEmulator(ids, spec["model"], spec["baudrate"], {int(k): v for k, v in spec["positions"].items()},
                          spec["firmware_version"], load, spec["boot_time_s"], spec["seed"])
    except ValueError as exc:  # a bad argument (baud rate, IDs): the node says which
        sys.stdout.write("error " + " ".join(str(exc).split()) + "\n")
        return 1
    try:
        sys.stdout.write(f"port {emu.open()}\n")
        sys.stdout.flush()
        for line in sys.stdin:
            sys.stdout.write(_answer(emu, ids, load, line) + "\n")
            sys.stdout.flush()
    except BrokenPipeError:  # the node went while it was answering
        child.quiet_stdout()
    finally:
        emu.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
