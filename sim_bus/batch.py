"""Many runs of one robot at once: the vectorized form of :func:`sim_bus.simulate.simulate`.

:func:`simulate_batch` steps ``R`` scenarios of the same robot together, sample by sample, with the
state of every run in ``(R, n)`` arrays: the controllers, the sensors, the faults and the semi-implicit
Euler sub-steps of :class:`~sim_bus.chain.ChainPlant` are array operations over all runs, and only the
link side's articulated-body algorithm is called per run (pinocchio has no batched form). Where numba is
installed (a dependency) and ``MRR_ENGINE`` is not ``python``, a sample's sub-steps run instead in one
compiled call for every run (:mod:`sim_bus._plant_kernels`, with its own articulated-body algorithm on the
link model as arrays); a test holds it to the numpy form. Each run keeps its own plant (the scenario's true
parameters and payloads), motion, noise seed and faults. The arithmetic is that of
:func:`~sim_bus.simulate.simulate` and :func:`~sim_bus.chain.accelerations`; a test holds the two forms
together (to rounding) on runs with the same number of sub-steps.

Two differences, both said where they apply: every run is integrated with the batch's largest sub-step
count (one run's stiffer truth asks for more), and a run whose plant diverges is stopped and reported in
:attr:`BatchResult.diverged` (its samples from then on are NaN) instead of stopping the others.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from operator import attrgetter
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrr_contract.config import RobotConfig
from mrr_contract.errors import ConfigError
from mrr_contract.logs import SampleLog
from mrr_contract.scenario import FaultConfig, ScenarioConfig

from .chain import ChainParams, LinkArrays, _pinocchio, axes_geometry, link_arrays, link_inertia_matrices
from .control import BatchController
from .faults import OUTPUT
from .simulate import ClosedLoop, assemble, sample_log
from .truth import PlantTruth, friction_eq4_array

__all__ = ["BatchResult", "engine", "simulate_batch"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class BatchResult:
    """What ``R`` runs of one robot gave, arrays of shape ``(samples, R, modules)``.

    Attributes:
        t: sample times [s], shared by every run.
        names: each run's scenario name.
        module_ids: the modules, column order.
        q, qd, tau_s: what each module measured (motor angle reflected to the joint [rad], velocity
            [rad/s] with noise, torque sensor [Nm] with noise), quantized as the scenario says.
        tau_cmd: each controller's command [Nm, rotor side].
        applied: what each actuator delivered [Nm, rotor side] (the command, or what a fault made of it).
        substeps: integration sub-steps per sample, every run.
        diverged: run index -> why its plant was stopped (its samples from then on are NaN).
        stamps: each sample's stamp ``(samples, R, modules)`` [s] where the truth has stamp jitter or losses
            (else ``None``: every stamp is ``t``); kept: which samples arrive (``None``: all).
        engine: what stepped the sub-steps: ``"compiled"`` (:mod:`sim_bus._plant_kernels`) or ``"python"``.
    """

    t: F64
    names: list[str]
    module_ids: list[int]
    q: F64
    qd: F64
    tau_s: F64
    tau_cmd: F64
    applied: F64
    substeps: int
    diverged: dict[int, str]
    stamps: F64 | None = None
    kept: NDArray[np.bool_] | None = None
    engine: str = "python"

    def select(self, runs: Sequence[int]) -> BatchResult:
        """The runs ``runs`` alone (in that order), as if they had been the batch: their arrays, names, divergences."""
        idx = list(runs)
        where = {r: k for k, r in enumerate(idx)}

        def take(x: F64) -> F64:
            out: F64 = x[:, idx]
            return out

        return BatchResult(
            t=self.t,
            names=[self.names[r] for r in idx],
            module_ids=self.module_ids,
            q=take(self.q),
            qd=take(self.qd),
            tau_s=take(self.tau_s),
            tau_cmd=take(self.tau_cmd),
            applied=take(self.applied),
            substeps=self.substeps,
            diverged={where[r]: why for r, why in self.diverged.items() if r in where},
            stamps=None if self.stamps is None else take(self.stamps),
            kept=None if self.kept is None else self.kept[:, idx],
            engine=self.engine,
        )

    def log(self, run: int) -> SampleLog:
        """Run ``run``'s samples as a module-interleaved :class:`SampleLog`, as :func:`simulate` writes it."""
        return sample_log(
            f"<simulation {self.names[run]}>",
            self.t,
            self.module_ids,
            self.q[:, run],
            self.qd[:, run],
            self.tau_cmd[:, run],
            self.tau_s[:, run],
            None if self.stamps is None else self.stamps[:, run],
            None if self.kept is None else self.kept[:, run],
        )


def _stack(loops: Sequence[ClosedLoop], get: Callable[[ClosedLoop], Sequence[float]]) -> F64:
    return np.array([list(get(lp)) for lp in loops], dtype=np.float64)


def _desired(loops: Sequence[ClosedLoop], n: int) -> tuple[F64, F64, F64, F64]:
    """Each run's desired sums of sines, zero-padded to one length: amplitudes, frequencies, phases
    ``(R, n, K)`` and offsets ``(R, n)``."""
    K = max(len(d.amplitudes) for lp in loops for d in lp.desired)
    R = len(loops)
    amp, freq, phase = (np.zeros((R, n, K)) for _ in range(3))
    offset = np.zeros((R, n))
    for r, lp in enumerate(loops):
        for i, d in enumerate(lp.desired):
            k = len(d.amplitudes)
            amp[r, i, :k], freq[r, i, :k], phase[r, i, :k] = d.amplitudes, d.frequencies, d.phases
            offset[r, i] = d.offset
    return amp, freq, phase, offset


def _check_batch(scenarios: Sequence[ScenarioConfig], robot: RobotConfig) -> None:
    """What :func:`simulate` would refuse in any run, and runs of another duration or rate than the first's."""
    if not scenarios:
        raise ValueError("simulate_batch needs at least one scenario")
    first = scenarios[0]
    ids = [m.id for m in robot.modules]
    # what a batch shares: its clock, and the plant's coupling (one geometry for every run)
    shared = [(name, attrgetter(name)) for name in ("duration", "rate", "plant.coupling")]
    problems = []
    for k, sc in enumerate(scenarios):
        problems += [
            (f"scenarios.{k}.{name}", f"is {get(sc)!r}; the batch's first run has {get(first)!r}")
            for name, get in shared
            if get(sc) != get(first)
        ]
        named = [("faults", [f.module for f in sc.faults]), ("trajectories", list(sc.trajectories))]
        named += [("plant.modules", list(sc.plant.modules)), ("plant.payloads", [p.module for p in sc.plant.payloads])]
        problems += [
            (f"scenarios.{k}.{where}", f"names module {m}; the robot has modules {ids}")
            for where, modules in named
            for m in modules
            if m not in ids
        ]
    if problems:
        raise ConfigError(f"batch of robot {robot.name!r}", problems)


def simulate_batch(
    scenarios: Sequence[ScenarioConfig],
    robot: RobotConfig,
    progress: Callable[[float], None] | None = None,
) -> BatchResult:
    """Run ``scenarios`` (same duration and rate) on ``robot`` together.

    Args:
        scenarios: one per run; each its own seed, noise, motion, faults and plant truth.
        robot: the robot file every run's controllers and detectors know (the plant is its truth).
        progress: called with the fraction done, about 20 times.

    Raises:
        ConfigError: runs of different durations or rates, or a scenario naming a module the robot lacks.
    """
    _check_batch(scenarios, robot)
    pin = _pinocchio()
    ids = [m.id for m in robot.modules]
    n, R = len(ids), len(scenarios)
    loops = [assemble(robot, sc) for sc in scenarios]
    plants = [lp.plant for lp in loops]
    params = [pl.p for pl in plants]
    S = max(pl.substeps for pl in plants)
    dt = 1.0 / scenarios[0].rate
    T = round(scenarios[0].duration * scenarios[0].rate) + 1
    h = dt / S

    # the plant's truth per run, (R, n): the chain's and the truth models' (sim_bus.truth)
    K, D = _stack(loops, lambda lp: lp.plant.p.K), _stack(loops, lambda lp: lp.plant.p.D)
    Im, gamma = _stack(loops, lambda lp: lp.plant.p.rotor_inertia), _stack(loops, lambda lp: lp.plant.p.gear_ratio)
    truth = PlantTruth([pl.truth.joints[0] for pl in plants])
    in_class = truth.in_class
    with_friction = params[0].friction
    q, th = _stack(loops, lambda lp: lp.plant.q), _stack(loops, lambda lp: lp.plant.th)
    qd, thd = _stack(loops, lambda lp: lp.plant.qd), _stack(loops, lambda lp: lp.plant.thd)
    z = _stack(loops, lambda lp: lp.plant.z)
    truth.start_encoders(th, thd, dt)
    fixed = params[0].fixed_geometry
    # the controllers: the robot file's (nominal) actuator, each run's gains
    mods = robot.modules
    controller = BatchController(mods, [sc.controller for sc in scenarios])
    amp, freq, phase, offset = _desired(loops, n)
    # each run's noise, drawn as simulate() draws it: (T, n) velocity, then (T, n) torque, from its seed
    v_noise, t_noise = np.empty((T, R, n)), np.empty((T, R, n))
    for r, sc in enumerate(scenarios):
        rng = np.random.default_rng(sc.seed)
        v_noise[:, r] = sc.noise.velocity * rng.standard_normal((T, n))
        t_noise[:, r] = sc.noise.torque * rng.standard_normal((T, n))
    vq = np.array([[sc.noise.velocity_quantum] for sc in scenarios])
    tq = np.array([[sc.noise.torque_quantum] for sc in scenarios])
    quantize_v, quantize_t = bool(np.any(vq > 0)), bool(np.any(tq > 0))
    limits = np.array([m.torque_limit if m.torque_limit is not None else np.inf for m in mods])
    faulty: list[tuple[int, list[tuple[int, FaultConfig]]]] = [
        (r, [(ids.index(f.module), f) for f in sc.faults]) for r, sc in enumerate(scenarios) if sc.faults
    ]
    carrying = [r for r, lp in enumerate(loops) if lp.payloads]

    links = [link_arrays(pl.p) for pl in plants] if _kernels() is not None else []
    stepper = (
        _CompiledSubsteps(links, K, D, Im, gamma, truth, params[0])
        if links and all(lk is not None for lk in links)
        else None
    )
    out = {name: np.full((T, R, n), np.nan) for name in ("q", "qd", "tau_s", "tau_cmd", "applied")}
    diverged: dict[int, str] = {}
    alive = np.ones(R, dtype=bool)
    live = list(range(R))
    step_report = max(1, T // 20)
    qdd = np.zeros((R, n))
    # the friction's velocity predictor (ChainPlant.advance): the last sub-step's thdd, the last delivered u
    thdd_prev, u_prev = np.zeros((R, n)), None
    # a run that diverges overflows before it is caught and stopped: no warnings for it
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(T):
            t = k * dt
            # each module measures its own q, qd, tau_s (measure_and_command), as its sensors' truths read them
            tau_s = K * (th - q) + D * (thd - qd)
            if in_class:
                q_m, qd_m, ts_m = th, thd + v_noise[k], tau_s + t_noise[k]
            else:
                truth.at(t)
                q_m, qd_m, ts_m = truth.measure(th, thd, tau_s, v_noise[k], t_noise[k], dt)
            if quantize_v:
                qd_m = np.where(vq > 0.0, vq * np.round(qd_m / np.where(vq > 0.0, vq, 1.0)), qd_m)
            if quantize_t:
                ts_m = np.where(tq > 0.0, tq * np.round(ts_m / np.where(tq > 0.0, tq, 1.0)), ts_m)
            # the desired motion: q_d = offset + sum A sin(w t + phi) and its derivatives
            arg = freq * t + phase
            s, c = np.sin(arg), np.cos(arg)
            q_d = offset + np.sum(amp * s, axis=2)
            qd_d = np.sum(amp * freq * c, axis=2)
            qdd_d = -np.sum(amp * freq * freq * s, axis=2)
            cmd = controller.command(q_m, qd_m, ts_m, q_d, qd_d, qdd_d)
            finite = np.isfinite(q_m + qd_m + ts_m + cmd)
            # one test on the whole batch first: most samples stop no run
            if not finite.all():
                for r in np.flatnonzero(alive & ~np.all(finite, axis=1)).tolist():
                    i = int(np.flatnonzero(~np.isfinite(q_m[r] + qd_m[r] + ts_m[r] + cmd[r]))[0])
                    diverged[r] = (
                        f"the simulated plant diverged at t={t:.3f} s (module {ids[i]}: q={q_m[r, i]:.6g}, "
                        f"qd={qd_m[r, i]:.6g}, tau_s={ts_m[r, i]:.6g})"
                    )
                    alive[r] = False
                    q[r] = th[r] = qd[r] = thd[r] = z[r] = 0.0
                    live.remove(r)
            # what each actuator delivers: its faults' output, within its torque limit (ActuatorFaults.applied)
            u = cmd.copy()
            for r, faults in faulty:
                for i, f in faults:
                    if f.onset <= t and (f.end is None or t < f.end):
                        u[r, i] = OUTPUT[f.kind](f, t, float(u[r, i]))
            u = np.clip(u, -limits, limits)
            # what the actuators deliver: k(T) u (sim_bus.truth)
            u_del = u if in_class else truth.delivered(u)
            out["q"][k], out["qd"][k], out["tau_s"][k], out["tau_cmd"][k], out["applied"][k] = q_m, qd_m, ts_m, cmd, u
            if diverged:
                for array in out.values():
                    array[k, ~alive] = np.nan
            for r in carrying:
                if loops[r].carry(t) and stepper is not None:
                    stepper.inertia[r] = link_inertia_matrices(params[r])
            # chain.predicted_accelerations: the last sub-step's thdd and the step of u at this sample
            a = thdd_prev if u_prev is None else thdd_prev + (u_del - u_prev) / (Im * gamma)
            if stepper is not None:
                a = np.ascontiguousarray(a, dtype=np.float64)
                stepper.advance(S, h, alive, q, qd, th, thd, z, a, u_del, truth)
            else:
                # the rotors' geometry, once per sample (ChainPlant.advance); A, dA as batched matrices for matmul
                if fixed is not None:
                    A_T: F64 = np.asarray(fixed.A).T  # shared by every run: tau A, qdd A^T
                    dA = None if fixed.dA is None else np.broadcast_to(fixed.dA, (R, n, n, n))
                    A_runs = None
                else:
                    A_runs, dA = _geometry_batch(q, params, live, pin)
                dA_flat = None if dA is None else np.ascontiguousarray(dA).reshape(R, n * n, n)
                for _ in range(S):
                    tau_s = K * (th - q) + D * (thd - qd)
                    # the friction at the sub-step's midpoint velocity, thd + h/2 thdd (chain.midpoint_velocities)
                    thd_mid = thd + 0.5 * h * a
                    # I_m w_dot = u - F - tau_s / gamma with the true friction, eq (1)-(3)
                    if not with_friction:
                        spin = u_del - tau_s / gamma
                    elif in_class:
                        F = friction_eq4_array(
                            thd_mid, tau_s, truth.B, truth.Fc, truth.Fs, truth.Ftau, truth.g1, truth.g2
                        )
                        spin = u_del - F - tau_s / gamma
                    else:
                        F, z = truth.rotor_torques(z, th, thd_mid, tau_s, h)
                        spin = u_del - F - tau_s / gamma
                    # the rotors' reaction on the links, -A^T (I_m w_dot)
                    tau_link = tau_s - (spin @ A_T.T if A_runs is None else (spin[:, None, :] @ A_runs)[:, 0, :])
                    Adot_qd: F64 | float = 0.0
                    if dA_flat is not None:
                        assert A_runs is not None or fixed is not None
                        # A_dot[i, j] = sum_m dA[i, j, m] qd_m
                        Adot = (dA_flat @ qd[:, :, None]).reshape(R, n, n)
                        Aqd = (A_runs @ qd[:, :, None])[:, :, 0] if A_runs is not None else qd @ A_T
                        Iw = Im * (gamma * thd + Aqd)
                        # -A_dot^T (I_m w) + dT_rot/dq, dT_rot/dq_m = sum_ij I_mi w_i dA[i, j, m] qd_j
                        outer = (Iw[:, :, None] * qd[:, None, :]).reshape(R, 1, n * n)
                        tau_link = tau_link - (Iw[:, None, :] @ Adot)[:, 0, :] + (outer @ dA_flat)[:, 0, :]
                        Adot_qd = (Adot @ qd[:, :, None])[:, :, 0]
                    # link side: H(q) qdd + C(q, qd) qd + g(q) = tau_s + tau_r, per run
                    for r in live:
                        p = params[r]
                        qdd[r] = pin.aba(p.model, p.data, q[r], qd[r], tau_link[r])
                    # motor side, eq (1)-(3), (13): gamma thdd = w_dot - A qdd - A_dot qd
                    A_qdd = qdd @ A_T if A_runs is None else (A_runs @ qdd[:, :, None])[:, :, 0]
                    thdd = (spin / Im - Adot_qd - A_qdd) / gamma
                    a = thdd
                    # semi-implicit Euler: velocities first, positions with the new velocities
                    qd = qd + h * qdd
                    thd = thd + h * thdd
                    q = q + h * qd
                    th = th + h * thd
            thdd_prev, u_prev = a, u_del
            if progress is not None and (k % step_report == 0 or k == T - 1):
                progress((k + 1) / T)
    stamps, kept = truth.timing([sc.seed for sc in scenarios], T, dt)
    return BatchResult(
        t=np.arange(T, dtype=np.float64) * dt,
        names=[sc.name for sc in scenarios],
        module_ids=ids,
        substeps=S,
        diverged=diverged,
        stamps=stamps,
        kept=kept,
        engine="python" if stepper is None else "compiled",
        **out,
    )


def engine() -> str:
    """What :func:`simulate_batch` steps its sub-steps with here: ``"compiled"`` when numba is installed (the fast
    extra) and ``MRR_ENGINE`` is not ``python``, else ``"python"`` (numpy, and pinocchio's ``aba`` per run)."""
    return "compiled" if _kernels() is not None else "python"


def _kernels() -> ModuleType | None:
    """:mod:`sim_bus._plant_kernels`, or ``None`` without numba or with ``MRR_ENGINE=python``."""
    if os.environ.get("MRR_ENGINE", "").strip().lower() == "python":
        return None
    try:
        from . import _plant_kernels as kernels  # noqa: PLC0415 - numba loads only when asked for
    except ImportError:
        return None
    return kernels


class _CompiledSubsteps:
    """The sub-step loop of :func:`simulate_batch` as one compiled call per sample (:func:`_plant_kernels.advance`),
    with each run's link model as arrays (:func:`~sim_bus.chain.link_arrays`) instead of pinocchio's objects."""

    def __init__(
        self,
        links: Sequence[LinkArrays | None],
        K: F64,
        D: F64,
        Im: F64,
        gamma: F64,
        truth: PlantTruth,
        first: ChainParams,
    ) -> None:
        kernels = _kernels()
        assert kernels is not None and all(lk is not None for lk in links)
        self._kernels = kernels
        arrays = [lk for lk in links if lk is not None]

        def stack(name: str) -> F64:
            return np.ascontiguousarray(np.array([getattr(lk, name) for lk in arrays], dtype=np.float64))

        self.R_place, self.p_place, self.axis = stack("R_place"), stack("p_place"), stack("axis")
        self.inertia, self.armature = stack("inertia"), stack("armature")
        self.gravity = np.ascontiguousarray(arrays[0].gravity, dtype=np.float64)
        self.K, self.D, self.Im, self.gamma = (np.ascontiguousarray(x, dtype=np.float64) for x in (K, D, Im, gamma))
        self._rows = np.ascontiguousarray(np.array([getattr(truth, f) for f in kernels.TRUTH_FIELDS]))
        self._thermal = truth.thermal
        self._lugre = np.ascontiguousarray(truth.lugre_mask)
        self._friction = first.friction
        n = first.n
        fixed = first.fixed_geometry
        self._fixed = fixed is not None
        self._A = np.zeros((n, n)) if fixed is None else np.ascontiguousarray(np.asarray(fixed.A, dtype=np.float64))
        dA = None if fixed is None else fixed.dA
        self._dA = np.zeros((n, n, n)) if dA is None else np.ascontiguousarray(dA, dtype=np.float64)
        # the velocity terms: every chain whose geometry changes with q has them; a fixed one when its dA is not 0
        self._use_dA = fixed is None or dA is not None

    def advance(
        self,
        S: int,
        h: float,
        alive: NDArray[np.bool_],
        q: F64,
        qd: F64,
        th: F64,
        thd: F64,
        z: F64,
        a: F64,
        u: F64,
        truth: PlantTruth,
    ) -> None:
        """One sample of every live run, in place (``a``: the friction's predictor in, the last sub-step's out)."""
        if self._thermal:
            # B, Fc, Fs at this sample's temperature (PlantTruth.at)
            self._rows[0], self._rows[1], self._rows[2] = truth.B_t, truth.Fc_t, truth.Fs_t
        self._kernels.advance(
            S, h, alive, q, qd, th, thd, z, a, np.ascontiguousarray(u, dtype=np.float64), self.K, self.D, self.Im,
            self.gamma, self._rows, self._lugre, self._friction, self._fixed, self._A, self._dA, self._use_dA,
            self.R_place, self.p_place, self.axis, self.inertia, self.armature, self.gravity,
        )  # fmt: skip


def _geometry_batch(q: F64, params: Sequence[ChainParams], live: Sequence[int], pin: Any) -> tuple[F64, F64]:
    """Each run's rotor geometry at its ``q`` (as :func:`~sim_bus.chain.rotor_geometry` per run)."""
    R, n = q.shape
    Z = np.zeros((R, n, 3))
    for r in live:
        p = params[r]
        Z[r] = np.asarray(pin.computeJointJacobians(p.model, p.data, q[r])[3:6, :]).T
    return axes_geometry(Z)
