"""Running a scenario: plant, per-module controllers, faults and sensors, sampled as module hardware would.

At each sample instant ``t_k`` (rate from the scenario, 1 kHz by default) every module
measures its own ``q``, ``qd`` (motor encoder, reflected to the joint) and ``tau_s``
(joint torque sensor), with seeded noise and optional quantization; its controller
computes the command ``tau_cmd``; the actuator delivers it, or what a fault makes of it,
held until ``t_{k+1}`` while the plant integrates with sub-steps. The sample log holds
exactly what a module publishes: ``t, module, q, qd, tau_cmd, tau_s``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mrr_contract.config import RobotConfig, load_robot_config
from mrr_contract.errors import ConfigError, PlantDivergedError
from mrr_contract.logs import SampleLog
from mrr_contract.scenario import NoiseConfig, PayloadConfig, PlantConfig, ScenarioConfig

from .chain import ChainParams, ChainPlant, build_chain, carry, stable_substeps
from .control import JointTorqueController
from .faults import ActuatorFaults
from .trajectory import SineTrajectory, default_trajectory

__all__ = ["ClosedLoop", "SimResult", "assemble", "initial_state", "measure_and_command", "simulate"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class SimResult:
    """A run: the sample log and the truth behind it (arrays of shape (samples, modules)).

    Attributes:
        log: the samples as the modules publish them (rows interleaved per instant).
        t: sample times [s].
        applied: actuator output torques held from each sample [Nm, rotor side].
        command: controller commands [Nm] (what the log's ``tau_cmd`` holds).
        q_link, qd_link: link angles [rad] and velocities [rad/s].
        th, thd, thdd: motor angle, velocity, acceleration (joint side) at the sample.
        qdd_link: link accelerations at the sample [rad/s^2].
        tau_s: true sensor torque [Nm]; q_des: desired angle [rad].
        module_ids: column order.
        substeps: integration sub-steps per sample used.
    """

    log: SampleLog
    t: F64
    applied: F64
    command: F64
    q_link: F64
    qd_link: F64
    th: F64
    thd: F64
    thdd: F64
    qdd_link: F64
    tau_s: F64
    q_des: F64
    module_ids: list[int]
    substeps: int


def initial_state(params: ChainParams, q0: list[float], qd0: list[float]) -> list[float]:
    """State on the desired start (position and velocity), springs preloaded against gravity (``tau_s = g(q0)``)."""
    from .chain import _pinocchio  # noqa: PLC0415 - pinocchio stays optional

    pin = _pinocchio()
    g = pin.computeGeneralizedGravity(params.model, params.data, np.asarray(q0, dtype=float)).tolist()
    th0 = [q0[i] + g[i] / params.K[i] for i in range(params.n)]
    return q0 + th0 + list(qd0) + list(qd0)


@dataclass
class ClosedLoop:
    """The plant with one controller per module, ready to step (what :func:`simulate` and the live bus share).

    Attributes:
        payloads: the scenario's payloads on this chain's modules; :meth:`carry` puts on the links those
            carried at a given time.
    """

    plant: ChainPlant
    desired: list[SineTrajectory]
    controllers: list[JointTorqueController]
    payloads: list[PayloadConfig]
    _carried: tuple[int, ...] = ()

    def carry(self, t: float) -> None:
        """The links carry, from ``t``, the payloads picked up and not yet released (their inertia changes)."""
        now = tuple(k for k, pl in enumerate(self.payloads) if pl.at <= t and (pl.until is None or t < pl.until))
        if now == self._carried:
            return
        ids = self.plant.p.module_ids
        per_link: list[list[tuple[float, list[float]]]] = [[] for _ in ids]
        for k in now:
            pl = self.payloads[k]
            per_link[ids.index(pl.module)].append((pl.mass, pl.com))
        carry(self.plant.p, per_link)
        self._carried = now


def on_modules(plant: PlantConfig, ids: Sequence[int]) -> PlantConfig:
    """The part of a plant truth that concerns modules ``ids`` (a live chain holds only some of its inventory)."""
    return PlantConfig(
        modules={m: t for m, t in plant.modules.items() if m in ids},
        payloads=[pl for pl in plant.payloads if pl.module in ids],
    )


def assemble(
    robot: RobotConfig, scenario: ScenarioConfig, t0: float = 0.0, previous: ChainPlant | None = None
) -> ClosedLoop:
    """Plant and controllers of ``robot`` at time ``t0``.

    Every module starts on its desired motion with its spring preloaded, except that the leading
    modules of ``previous`` (a chain being extended or shortened) keep their state.
    """
    params = build_chain(robot, truth=scenario.plant)
    desired = [
        SineTrajectory.from_config(cfg) if (cfg := scenario.trajectories.get(m.id)) else default_trajectory(m.id)
        for m in robot.modules
    ]
    controllers = [JointTorqueController(m, desired[i], scenario.controller) for i, m in enumerate(robot.modules)]
    q0, qd0 = [d(t0)[0] for d in desired], [d(t0)[1] for d in desired]
    x = initial_state(params, q0, qd0)
    n = params.n
    if previous is not None:
        keep = min(previous.p.n, n)
        for block, old in enumerate((previous.q, previous.th, previous.qd, previous.thd)):
            x[block * n : block * n + keep] = old[:keep]
    # the scenario's sub-steps, or more where the springs are stiffer than it assumed
    substeps = max(scenario.substeps, stable_substeps(params, q0, 1.0 / scenario.rate))
    loop = ClosedLoop(ChainPlant(params, x, substeps=substeps), desired, controllers, list(scenario.plant.payloads))
    loop.carry(t0)
    return loop


def measure_and_command(
    loop: ClosedLoop, t: float, v_noise: Sequence[float], t_noise: Sequence[float], noise: NoiseConfig
) -> tuple[list[tuple[float, float, float]], list[float], list[float]]:
    """Each module's measurement ``(q, qd, tau_s)`` at ``t`` (noise added, quantized) and its controller's command.

    Returns the measurements, the commands and the true sensor torques.

    Raises:
        PlantDivergedError: the plant's state is no longer finite (no sample is made of it).
    """
    plant = loop.plant
    tau_s = plant.tau_s()
    vq, tq = noise.velocity_quantum, noise.torque_quantum
    meas, cmd = [], []
    for i, controller in enumerate(loop.controllers):
        qd_m = plant.thd[i] + v_noise[i]
        ts_m = tau_s[i] + t_noise[i]
        if vq > 0.0:
            qd_m = vq * round(qd_m / vq)
        if tq > 0.0:
            ts_m = tq * round(ts_m / tq)
        q_m = plant.th[i]
        c = controller.command(t, q_m, qd_m, ts_m)
        if not math.isfinite(q_m + qd_m + ts_m + c):
            raise PlantDivergedError(
                f"the simulated plant diverged at t={t:.3f} s (module {loop.controllers[i].module.id}: "
                f"q={q_m:.6g}, qd={qd_m:.6g}, tau_s={ts_m:.6g}): the motion left the range its friction "
                "model covers, as after a long fault that ends abruptly"
            )
        meas.append((q_m, qd_m, ts_m))
        cmd.append(c)
    return meas, cmd, tau_s


def simulate(
    scenario: ScenarioConfig,
    robot: RobotConfig | None = None,
    progress: Callable[[float], None] | None = None,
) -> SimResult:
    """Run ``scenario`` on ``robot`` (default: the scenario's robot file, else the paper's)."""
    if robot is None:
        robot = load_robot_config(scenario.robot)
    ids = [m.id for m in robot.modules]
    n = len(ids)
    source = f"scenario {scenario.name!r}"
    faults = ActuatorFaults(scenario.faults, ids, source=source, limits=[m.torque_limit for m in robot.modules])
    # what names a module the robot lacks, said before anything is built
    problems = [
        (f"{where}.{m}", f"the robot has no module {m} ({ids})")
        for where, named in (("trajectories", scenario.trajectories), ("plant.modules", scenario.plant.modules))
        for m in sorted(named)
        if m not in ids
    ]
    problems += [
        (f"plant.payloads.{k}.module", f"is {pl.module}; the robot has modules {ids}")
        for k, pl in enumerate(scenario.plant.payloads)
        if pl.module not in ids
    ]
    if problems:
        raise ConfigError(source, problems)
    loop = assemble(robot, scenario)
    plant, desired = loop.plant, loop.desired
    T = round(scenario.duration * scenario.rate) + 1
    dt = 1.0 / scenario.rate

    rng = np.random.default_rng(scenario.seed)
    nz = scenario.noise
    v_noise = (nz.velocity * rng.standard_normal((T, n))).tolist()
    t_noise = (nz.torque * rng.standard_normal((T, n))).tolist()

    names = ("applied", "command", "q_link", "qd_link", "th", "thd", "thdd", "qdd_link", "tau_s", "q_des")
    rec = {k: np.empty((T, n)) for k in names}
    meas = np.empty((T, n, 3))
    step_report = max(1, T // 20)
    for k in range(T):
        t = k * dt
        meas[k], cmd, tau_s = measure_and_command(loop, t, v_noise[k], t_noise[k], nz)
        u = faults.applied(t, cmd)
        rec["q_link"][k] = plant.q
        rec["qd_link"][k] = plant.qd
        rec["th"][k] = plant.th
        rec["thd"][k] = plant.thd
        rec["tau_s"][k] = tau_s
        rec["command"][k] = cmd
        rec["applied"][k] = u
        rec["q_des"][k] = [d(t)[0] for d in desired]
        loop.carry(t)
        plant.advance(u, dt)
        # the acceleration the held torques gave at t_k (first sub-step's)
        rec["thdd"][k] = plant.last_thdd
        rec["qdd_link"][k] = plant.last_qdd
        if progress is not None and (k % step_report == 0 or k == T - 1):
            progress((k + 1) / T)

    t_arr: F64 = np.arange(T, dtype=np.float64) * dt
    log = SampleLog(
        path=f"<simulation {scenario.name}>",
        t=np.repeat(t_arr, n),
        module=np.tile(np.asarray(ids, dtype=np.int64), T),
        q=meas[:, :, 0].ravel(),
        qd=meas[:, :, 1].ravel(),
        tau_cmd=rec["command"].ravel(),
        tau_s=meas[:, :, 2].ravel(),
    )
    return SimResult(log=log, t=t_arr, module_ids=list(ids), substeps=plant.substeps, **rec)
