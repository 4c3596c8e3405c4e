"""Running a scenario: plant, per-module controllers, faults and sensors, sampled as module hardware would.

At each sample instant ``t_k`` (rate from the scenario, 1 kHz by default) every module
measures its own ``q``, ``qd`` (motor encoder, reflected to the joint) and ``tau_s``
(joint torque sensor), with seeded noise and optional quantization, or as the plant's sensor
truths read them (:mod:`sim_bus.truth`: gain, offset, encoder counts); its controller
computes the command ``tau_cmd``; the actuator delivers it, or what a fault makes of it (times its
torque constant), held until ``t_{k+1}`` while the plant integrates with sub-steps. The sample log holds
exactly what a module publishes: ``t, module, q, qd, tau_cmd, tau_s`` (with the truth's stamp jitter, and
without the samples it loses).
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

__all__ = ["ClosedLoop", "SimResult", "assemble", "initial_state", "measure_and_command", "sample_log", "simulate"]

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
        thd_friction: the motor velocity the friction acted at over the sample's first sub-step [rad/s]
            (its predicted midpoint, :func:`~sim_bus.chain.midpoint_velocities`).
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
    thd_friction: F64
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

    def carry(self, t: float) -> bool:
        """The links carry, from ``t``, the payloads picked up and not yet released (their inertia changes).

        Returns whether a link's inertia changed at ``t``."""
        now = tuple(k for k, pl in enumerate(self.payloads) if pl.at <= t and (pl.until is None or t < pl.until))
        if now == self._carried:
            return False
        ids = self.plant.p.module_ids
        per_link: list[list[tuple[float, list[float]]]] = [[] for _ in ids]
        for k in now:
            pl = self.payloads[k]
            per_link[ids.index(pl.module)].append((pl.mass, pl.com))
        carry(self.plant.p, per_link)
        self._carried = now
        return True


def on_modules(plant: PlantConfig, ids: Sequence[int]) -> PlantConfig:
    """The part of a plant truth that concerns modules ``ids`` (a live chain holds only some of its inventory)."""
    return PlantConfig(
        modules={m: t for m, t in plant.modules.items() if m in ids},
        payloads=[pl for pl in plant.payloads if pl.module in ids],
        realism=plant.realism,
    )


def assemble(
    robot: RobotConfig, scenario: ScenarioConfig, t0: float = 0.0, previous: ChainPlant | None = None
) -> ClosedLoop:
    """Plant and controllers of ``robot`` at time ``t0``.

    Every module starts on its desired motion with its spring preloaded, except that the leading
    modules of ``previous`` (a chain being extended or shortened) keep their state.
    """
    params = build_chain(robot, coupling=scenario.plant.coupling, truth=scenario.plant)
    desired = [
        SineTrajectory.from_config(cfg) if (cfg := scenario.trajectories.get(m.id)) else default_trajectory(m.id)
        for m in robot.modules
    ]
    controllers = [JointTorqueController(m, desired[i], scenario.controller) for i, m in enumerate(robot.modules)]
    q0, qd0 = [d(t0)[0] for d in desired], [d(t0)[1] for d in desired]
    x = initial_state(params, q0, qd0)
    n = params.n
    keep = 0
    if previous is not None:
        keep = min(previous.p.n, n)
        for block, old in enumerate((previous.q, previous.th, previous.qd, previous.thd)):
            x[block * n : block * n + keep] = old[:keep]
    # the scenario's sub-steps, or more where the springs are stiffer than it assumed
    dt = 1.0 / scenario.rate
    substeps = max(scenario.substeps, stable_substeps(params, q0, dt))
    plant = ChainPlant(params, x, substeps=substeps, t0=t0)
    plant.truth.start_encoders(np.asarray([plant.th]), np.asarray([plant.thd]), dt)
    if previous is not None:
        # the surviving modules keep their bristles and their encoders' counts
        plant.z[:keep] = previous.z[:keep]
        plant.truth.keep_state_of(previous.truth, keep)
    loop = ClosedLoop(plant, desired, controllers, list(scenario.plant.payloads))
    loop.carry(t0)
    return loop


def measure_and_command(
    loop: ClosedLoop, t: float, v_noise: Sequence[float], t_noise: Sequence[float], noise: NoiseConfig, dt: float
) -> tuple[list[tuple[float, float, float]], list[float], list[float]]:
    """Each module's measurement ``(q, qd, tau_s)`` at ``t`` (noise added, quantized) and its controller's command.

    ``dt`` is the sample interval [s] (an encoder's velocity is its counts' difference over it). Returns the
    measurements, the commands and the true sensor torques.

    Raises:
        PlantDivergedError: the plant's state is no longer finite (no sample is made of it).
    """
    plant = loop.plant
    plant.at(t)
    tau_s = plant.tau_s()
    truth = plant.truth
    if truth.in_class:
        q_r, qd_r = plant.th, [plant.thd[i] + v_noise[i] for i in range(plant.p.n)]
        ts_r = [tau_s[i] + t_noise[i] for i in range(plant.p.n)]
    else:
        read = truth.measure(
            np.asarray([plant.th]), np.asarray([plant.thd]), np.asarray([tau_s]), np.asarray([v_noise]),
            np.asarray([t_noise]), dt,
        )  # fmt: skip
        q_r, qd_r, ts_r = (x[0].tolist() for x in read)
    vq, tq = noise.velocity_quantum, noise.torque_quantum
    meas, cmd = [], []
    for i, controller in enumerate(loop.controllers):
        qd_m = qd_r[i]
        ts_m = ts_r[i]
        if vq > 0.0:
            qd_m = vq * round(qd_m / vq)
        if tq > 0.0:
            ts_m = tq * round(ts_m / tq)
        q_m = q_r[i]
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

    names: tuple[str, ...] = ("applied", "command", "q_link", "qd_link", "th", "thd", "thdd", "qdd_link")
    names += ("thd_friction", "tau_s", "q_des")
    rec = {k: np.empty((T, n)) for k in names}
    meas = np.empty((T, n, 3))
    step_report = max(1, T // 20)
    for k in range(T):
        t = k * dt
        meas[k], cmd, tau_s = measure_and_command(loop, t, v_noise[k], t_noise[k], nz, dt)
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
        rec["thd_friction"][k] = plant.last_thd_friction
        if progress is not None and (k % step_report == 0 or k == T - 1):
            progress((k + 1) / T)

    t_arr: F64 = np.arange(T, dtype=np.float64) * dt
    stamps, kept = plant.truth.timing([scenario.seed], T, dt)
    log = sample_log(
        f"<simulation {scenario.name}>",
        t_arr,
        ids,
        meas[:, :, 0],
        meas[:, :, 1],
        rec["command"],
        meas[:, :, 2],
        None if stamps is None else stamps[:, 0],
        None if kept is None else kept[:, 0],
    )
    return SimResult(log=log, t=t_arr, module_ids=list(ids), substeps=plant.substeps, **rec)


def sample_log(
    name: str,
    t: F64,
    ids: Sequence[int],
    q: F64,
    qd: F64,
    tau_cmd: F64,
    tau_s: F64,
    stamps: F64 | None = None,
    kept: NDArray[np.bool_] | None = None,
) -> SampleLog:
    """The samples of one run as the modules publish them, interleaved per instant: arrays ``(T, n)``, ``t`` the
    sampling instants ``(T,)``; ``stamps`` (each sample's own stamp) and ``kept`` (the samples that arrive) from
    the truth's timing, when it has one."""
    T, n = q.shape
    stamp = np.broadcast_to(t[:, None], (T, n)) if stamps is None else stamps
    rows = np.ones((T, n), dtype=bool) if kept is None else kept
    return SampleLog(
        path=name,
        t=np.ascontiguousarray(stamp[rows]),
        module=np.broadcast_to(np.asarray(ids, dtype=np.int64)[None, :], (T, n))[rows],
        q=q[rows],
        qd=qd[rows],
        tau_cmd=tau_cmd[rows],
        tau_s=tau_s[rows],
    )
