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

from .chain import ChainPlant
from .faults import ActuatorFaults
from .simulate import assemble, measure_and_command, on_modules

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
    def scheduled_faults(self) -> list[FaultConfig]:
        """Every fault of the scenario or injected since, on plugged modules or not."""
        return list(self._faults)

    @property
    def module_ids(self) -> list[int]:
        return [m.id for m in self.robot.modules]

    def _build(self, count: int, previous: ChainPlant | None) -> None:
        mods = self.inventory.modules[:count]
        # the plugged chain, for the plant; its ros2: block is the inventory's (the ROS 2 arm maps every joint and
        # publishes those plugged), left out here, where it would name modules not plugged
        plugged = {**self.inventory.model_dump(), "modules": [m.model_dump() for m in mods], "ros2": None}
        robot = RobotConfig.model_validate(plugged)
        ids = [m.id for m in mods]
        # the scenario's model mismatch and payloads, on the modules plugged
        scenario = self.scenario.model_copy(update={"plant": on_modules(self.scenario.plant, ids)})
        # all built before anything changes: a chain that cannot be assembled leaves the running one as it was
        loop = assemble(robot, scenario, t0=self.t, previous=previous)
        self.robot, self.loop, self.plant = robot, loop, loop.plant
        self.faults = self._actuators()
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
        self.faults = self._actuators()

    def _actuators(self) -> ActuatorFaults:
        """The faults on the plugged modules, and their actuators' limits."""
        ids = self.module_ids
        limits = [m.torque_limit for m in self.robot.modules]
        return ActuatorFaults([f for f in self._faults if f.module in ids], ids, limits=limits)

    def step(self) -> list[ModuleSample]:
        """Measure, control and advance one sample; returns each module's sample at the current time."""
        nz, n, t = self.scenario.noise, self.plant.p.n, self.t
        v_noise = (nz.velocity * self._rng.standard_normal(n)).tolist() if nz.velocity else [0.0] * n
        t_noise = (nz.torque * self._rng.standard_normal(n)).tolist() if nz.torque else [0.0] * n
        meas, cmd, _ = measure_and_command(self.loop, t, v_noise, t_noise, nz, self.dt)
        out = []
        truth = self.plant.truth
        jitter, lost = (None, None)
        if truth.any_timing:
            # the stamps' jitter and the samples lost on the way (sim_bus.truth), drawn here sample by sample
            jitter = np.clip(self._rng.standard_normal(n) * truth.jitter[0], -0.4 * self.dt, 0.4 * self.dt)
            lost = self._rng.uniform(size=n) < truth.drop[0]
        for i, (mid, (q_m, qd_m, ts_m), c) in enumerate(zip(self.module_ids, meas, cmd, strict=True)):
            if lost is None or not lost[i]:
                stamp = t if jitter is None else t + float(jitter[i])
                out.append(ModuleSample(mid, stamp, self._seq[mid], q_m, qd_m, c, ts_m))
            # a lost sample's seq is skipped, as a real module's would be: the agent counts it missed
            self._seq[mid] += 1
        self.loop.carry(t)
        self.plant.advance(self.faults.applied(t, cmd), self.dt)
        self.k += 1
        self.t = self.k * self.dt
        return out
