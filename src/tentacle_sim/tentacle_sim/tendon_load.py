"""Winch loads for the emulator from the tendon model: servo angles -> motor currents.

θ_A,i = direction_i (ticks_i − zero_i) 2π/4096 is the winch angle of servo i (its shaft
angle ``ticks`` in the emulator's true, multi-turn frame; ``zero`` where the winch is at
θ_A = 0). :func:`tentacle_model.solve` gives the flexion tendon tensions T_i (N) at
equilibrium; holding them takes the winch torque τ_i = T_i R^A_i (N m, towards winding),
so the motor draws I_i = direction_i τ_i / k_t (A) with the model's torque constant k_t.

:class:`TendonLoad` solves at every call, i.e. in the bus thread at every packet: for tests
that run a :class:`~tentacle_sim.emulator.BusEmulator` in their own process. The
``bus_emulator`` node uses :class:`ChainLoad`, a table of currents that the true chain (ideal
or physical, stepped in a child process on a timer: :mod:`tentacle_sim.chain_process`)
refreshes, so that no solve ever runs in the bus thread.
"""
from __future__ import annotations

import math

import numpy as np

from tentacle_model import TendonDesign, solve

from tentacle_driver import control_table as ct


class TendonLoad:
    """Motor currents of the winch servos under the design's tendon tensions.

    Args:
        design: the hardware (winch radii R^A, tendons, elastic bands).
        ids: servo ID of each winch, winch order (len M).
        zero_ticks: shaft angle of each servo at θ_A = 0, ticks (len M).
        directions: +1 or -1 per winch, winding sense of the servo (len M).
        model: servo model name (for k_t).
    """

    def __init__(self, design: TendonDesign, ids, zero_ticks, directions, model: str = "XM430-W350"):
        ids = [int(i) for i in ids]
        if len(ids) != design.num_winches:
            raise ValueError(f"ids: the design has {design.num_winches} winches, got {len(ids)} servo IDs")
        if len(zero_ticks) != len(ids) or len(directions) != len(ids):
            raise ValueError("zero_ticks, directions: need one value per servo ID")
        self.design = design
        self.ids = ids
        self.zero_ticks = [float(z) for z in zero_ticks]
        self.directions = [int(d) for d in directions]
        self.torque_constant = ct.model_spec(model).torque_constant_nm_per_a

    def winch_angles(self, shaft_ticks: dict) -> np.ndarray:
        """(M,) θ_A, rad, from each servo's true shaft angle (ticks)."""
        return np.array([d * (shaft_ticks[i] - z) * 2.0 * math.pi / ct.TICKS_PER_REV
                         for i, z, d in zip(self.ids, self.zero_ticks, self.directions)])

    def currents(self, shaft_ticks: dict) -> dict:
        """Motor current of each servo, A (signed in the servo's own sense)."""
        eq = solve(self.design, self.winch_angles(shaft_ticks))
        tension = np.asarray(eq.tension, dtype=float)
        return {i: d * float(t) * float(r) / self.torque_constant
                for i, d, t, r in zip(self.ids, self.directions, tension, self.design.winch_radii)}


class ChainLoad(TendonLoad):
    """Motor currents from the emulated rig's true chain (a
    :class:`~tentacle_sim.physical_chain.PhysicalChain`, or the ideal model of the build).

    A step costs milliseconds (a physical chain is also path dependent), so it is not
    evaluated per bus packet: the emulator node's truth timer steps it (in its own process,
    :class:`~tentacle_sim.chain_process.ChainProcess`) and hands the winch torques to
    :meth:`set_torque`, which replaces the current table in one assignment; :meth:`currents`
    (the bus thread, under the bus lock) returns the latest table whatever the positions.
    With ``chain`` given, :meth:`update` steps that chain in this process instead. Current of
    servo i: direction_i × (winch torque the chain puts on it) / k_t.

    Args:
        build: the build the chain is made of (R^A, the number of winches).
        ids, zero_ticks, directions, model: as for :class:`TendonLoad`.
        chain: a PhysicalChain of ``build`` stepped by :meth:`update` (optional).
    """

    def __init__(self, build, ids, zero_ticks, directions, model: str = "XM430-W350", chain=None):
        super().__init__(build, ids, zero_ticks, directions, model)
        self.chain = chain
        self.set_torque(np.zeros(build.num_winches) if chain is None else chain.winch_torque)

    def set_torque(self, torque) -> None:
        """Winch torques (M,) N m of the chain's latest state become the current table."""
        self._currents = {i: d * float(t) / self.torque_constant
                          for i, d, t in zip(self.ids, self.directions, torque)}

    def currents(self, shaft_ticks: dict) -> dict:
        """The currents of the chain's latest state, A (``shaft_ticks`` is not used)."""
        return self._currents

    def update(self, shaft_ticks: dict):
        """Step ``chain`` to the servos' shaft angles (ticks); returns its new ChainState."""
        state = self.chain.step(self.winch_angles(shaft_ticks))
        self.set_torque(state.winch_torque)
        return state
