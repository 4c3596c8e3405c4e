"""The simulated robot as a running bus: step sample by sample, inject faults, plug and unplug modules.

No transport here (see :mod:`sim_bus.service`): :class:`LiveRobot` advances the plant one
sample at a time and returns what each module's hardware would publish. The robot file is
the inventory of modules; the chain starts with the first ``initial`` of them, ``plug``
adds the next one at the distal end (extending the chain), ``unplug`` removes the distal
one (shortening it). Surviving modules keep their state; a plugged one starts on its
desired trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mrr_contract.config import RobotConfig
from mrr_contract.errors import ConfigError
from mrr_contract.scenario import FaultConfig, ScenarioConfig

from .chain import ChainPlant, build_chain, stable_substeps
from .control import ActuatorFaults, DesiredMotion, JointTorqueController, default_trajectory
from .simulate import initial_state

__all__ = ["LiveRobot", "ModuleSample"]


@dataclass(frozen=True)
class ModuleSample:
    """One module's measurement at one instant (the wire sample's fields)."""

    module: int
    t: float
    seq: int
    q: float
    qd: float
    tau_cmd: float
    tau_s: float


class LiveRobot:
    """The closed-loop plant of :mod:`sim_bus.simulate`, reconfigurable while it runs.

    Args:
        inventory: robot file listing every module that can be plugged, base first.
        initial: how many of them the chain starts with.
        scenario: rate, sub-steps, noise, controller gains, trajectories (its faults apply too).
    """

    def __init__(self, inventory: RobotConfig, initial: int, scenario: ScenarioConfig) -> None:
        if not 1 <= initial <= len(inventory.modules):
            raise ConfigError(
                inventory.source, [("modules", f"cannot start with {initial} of {len(inventory.modules)} modules")]
            )
        self.inventory = inventory
        self.scenario = scenario
        self.dt = 1.0 / scenario.rate
        self.t = 0.0
        self.k = 0
        self._rng = np.random.default_rng(scenario.seed)
        self._faults: list[FaultConfig] = list(scenario.faults)
        self._seq: dict[int, int] = {}
        self._build(initial, previous=None)

    @property
    def module_ids(self) -> list[int]:
        return [m.id for m in self.robot.modules]

    def _build(self, count: int, previous: ChainPlant | None) -> None:
        mods = self.inventory.modules[:count]
        self.robot = RobotConfig.model_validate(
            {**self.inventory.model_dump(), "modules": [m.model_dump() for m in mods]}
        )
        params = build_chain(self.robot)
        sc = self.scenario
        self.desired = [DesiredMotion(sc.trajectories.get(m.id, default_trajectory(m.id))) for m in mods]
        self.controllers = [JointTorqueController(m, self.desired[i], sc.controller) for i, m in enumerate(mods)]
        q0 = [d(self.t)[0] for d in self.desired]
        qd0 = [d(self.t)[1] for d in self.desired]
        x = initial_state(params, q0, qd0)
        n = len(mods)
        if previous is not None:
            # keep the surviving modules' state; new ones start on their desired motion
            keep = min(previous.p.n, n)
            for block, old in enumerate((previous.q, previous.th, previous.qd, previous.thd)):
                x[block * n : block * n + keep] = old[:keep]
        substeps = max(sc.substeps, stable_substeps(params, q0, self.dt))
        self.plant = ChainPlant(params, x, substeps=substeps)
        ids = [m.id for m in mods]
        self.faults = ActuatorFaults([f for f in self._faults if f.module in ids], ids)
        for m in ids:
            self._seq.setdefault(m, 0)

    def plug(self) -> int:
        """Add the next module of the inventory at the distal end; returns its id."""
        n = len(self.robot.modules)
        if n >= len(self.inventory.modules):
            raise ConfigError(
                self.inventory.source, [("modules", f"all {n} modules of the inventory are plugged already")]
            )
        self._build(n + 1, previous=self.plant)
        return self.robot.modules[-1].id

    def unplug(self, module: int) -> None:
        """Remove the distal module (only the tip of a serial chain comes off)."""
        ids = self.module_ids
        if module not in ids:
            raise ConfigError("unplug", [("module", f"{module} is not plugged (plugged: {ids})")])
        if module != ids[-1]:
            raise ConfigError(
                "unplug", [("module", f"only the distal module ({ids[-1]}) can be unplugged, not {module}")]
            )
        if len(ids) == 1:
            raise ConfigError("unplug", [("module", "the base module stays")])
        self._build(len(ids) - 1, previous=self.plant)

    def inject(self, fault: FaultConfig) -> None:
        """Add a fault (its onset and end in the robot's time)."""
        if fault.module not in self.module_ids:
            raise ConfigError("inject", [("module", f"{fault.module} is not plugged (plugged: {self.module_ids})")])
        self._faults.append(fault)
        self.faults = ActuatorFaults([f for f in self._faults if f.module in self.module_ids], self.module_ids)

    def step(self) -> list[ModuleSample]:
        """Measure, control and advance one sample; returns each module's sample at the current time."""
        plant, nz = self.plant, self.scenario.noise
        t = self.t
        tau_s = plant.tau_s()
        n = plant.p.n
        v_noise = nz.velocity * self._rng.standard_normal(n) if nz.velocity else np.zeros(n)
        t_noise = nz.torque * self._rng.standard_normal(n) if nz.torque else np.zeros(n)
        out, cmd = [], []
        for i, mid in enumerate(self.module_ids):
            qd_m = plant.thd[i] + float(v_noise[i])
            ts_m = tau_s[i] + float(t_noise[i])
            if nz.velocity_quantum > 0.0:
                qd_m = nz.velocity_quantum * round(qd_m / nz.velocity_quantum)
            if nz.torque_quantum > 0.0:
                ts_m = nz.torque_quantum * round(ts_m / nz.torque_quantum)
            c = self.controllers[i].command(t, plant.th[i], qd_m, ts_m)
            cmd.append(c)
            out.append(ModuleSample(mid, t, self._seq[mid], plant.th[i], qd_m, c, ts_m))
            self._seq[mid] += 1
        plant.advance(self.faults.applied(t, cmd), self.dt)
        self.k += 1
        self.t = self.k * self.dt
        return out
