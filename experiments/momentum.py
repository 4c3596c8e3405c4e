"""The generalized momentum observer of the whole chain: the centralized reference the study compares with.

De Luca and Mattone (ICRA 2003); Haddadin, De Luca and Albu-Schaeffer (T-RO 2017). Unlike the
paper's scheme it needs every module's state at once and the chain's full rigid-body model, so it
runs offline only, over a log that holds every module's samples at the same instants.

With the joint and its rotor taken as rigid (``th = q``; the torque sensors are stiff), the chain's
kinetic energy is ``T = 1/2 qd^T H(q) qd + 1/2 sum_i I_mi w_i^2``, ``w = (G + A(q)) qd`` (the rotors
of :mod:`sim_bus.chain`), so the generalized momentum is ``p = M(q) qd`` with
``M = H + (G + A)^T I_m (G + A)``, and Lagrange's equations give

    p_dot = tau - g(q) + dT/dq,     tau = gamma (tau_cmd - F(qd, tau_s))        (joint side)

The observer integrates that with its own residual fed back,

    r = K_O [p(t) - p(0) - int_0^t (tau - g + dT/dq + r) ds]

so each channel follows ``r_dot = K_O (tau_ext - r)``: a first-order filter of whatever torque the
model leaves out. An actuator that delivers ``tau_cmd - zeta`` leaves ``-gamma zeta`` out; the
residual reported per module is ``e = -r / gamma`` [Nm, rotor side], which tends to ``zeta`` (the
paper's ``e`` tends to ``(alpha / beta) zeta``). ``dT/dq`` holds the links' ``C(q, qd)^T qd``
(pinocchio) and the rotors' gyroscopic part.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from module_agent.core import Threshold
from module_agent.factory import detector_params
from module_agent.offline import calibrate_runs
from module_agent.replay import ModuleSummary, summarize
from mrr_contract.config import DetectorConfig, RobotConfig
from mrr_contract.errors import ConfigError, LogFormatError
from mrr_contract.friction import friction_torque
from mrr_contract.logs import SampleLog
from sim_bus.chain import build_chain, rotor_geometry

__all__ = ["calibrate_momentum", "momentum_residuals", "momentum_rows"]

F64 = NDArray[np.float64]


def _instants(log: SampleLog, ids: list[int]) -> dict[str, F64]:
    """The log's columns as ``(T, n)`` arrays, module order ``ids``; every module at the same instants."""
    idx = [log.rows_of(m) for m in ids]
    if len({i.size for i in idx}) != 1:
        raise LogFormatError(log.path, None, "the momentum observer needs every module at every instant")
    t = log.t[idx[0]]
    for m, i in zip(ids, idx, strict=True):
        if not np.array_equal(log.t[i], t):
            raise LogFormatError(log.path, None, f"module {m}'s samples are not at module {ids[0]}'s instants")
    return {name: np.column_stack([getattr(log, name)[i] for i in idx]) for name in ("q", "qd", "tau_cmd", "tau_s")} | {
        "t": t
    }


def momentum_residuals(log: SampleLog, robot: RobotConfig, config: DetectorConfig) -> dict[int, tuple[F64, F64]]:
    """Each module's ``(t, e)`` by the chain's momentum observer (``e = -r / gamma``, rotor side [Nm]).

    Each module's settings give its friction model (``theta_hat(0)``, not adapted) and the observer's
    gain (``observer_gain``, the same for every channel: the first module's).

    Raises:
        LogFormatError: the modules' samples are not at the same instants.
        ConfigError: the robot has no links for the plant model (``link`` entries or a URDF).
    """
    import pinocchio as pin  # noqa: PLC0415 - the sim extra's, as the plant's

    ids = [m.id for m in robot.modules]
    missing = [m for m in log.module_ids if m not in ids]
    if missing or sorted(log.module_ids) != sorted(ids):
        raise ConfigError(
            f"robot {robot.name!r}", [("modules", f"the log has modules {log.module_ids}, the robot {ids}")]
        )
    cols = _instants(log, ids)
    chain = build_chain(robot)
    model, data = chain.model, chain.data
    n = chain.n
    settings = [config.settings_for(m) for m in ids]
    theta = np.array(
        [detector_params(s, m, t_c=0.0, rho_c=1.0).theta_hat0 for s, m in zip(settings, robot.modules, strict=True)]
    )
    g1 = np.array([m.friction.g1 for m in robot.modules])
    g2 = np.array([m.friction.g2 for m in robot.modules])
    gamma = np.array(chain.gear_ratio)
    Im = np.array(chain.rotor_inertia)
    K = settings[0].observer_gain
    t, q, qd, tau_cmd, tau_s = cols["t"], cols["q"], cols["qd"], cols["tau_cmd"], cols["tau_s"]
    T = t.size
    # the model's actuator torque, joint side: gamma (tau_cmd - F(qd, tau_s)) at the nominal friction
    F = friction_torque(qd, tau_s, theta.T, g1, g2)  # (T, n)
    tau = gamma * (tau_cmd - F)
    r = np.zeros((T, n))
    integral = np.zeros(n)
    p0 = np.zeros(n)
    r_prev = np.zeros(n)
    for k in range(T):
        qk, vk = q[k], qd[k]
        geom = rotor_geometry(qk, chain)
        GA = np.diag(gamma) + np.asarray(geom.A)
        H = pin.crba(model, data, qk)
        H = np.triu(H) + np.triu(H, 1).T
        M = H + GA.T @ (Im[:, None] * GA)
        p = M @ vk
        # dT/dq: the links' C^T qd and the rotors' gyroscopic part sum_i I_mi w_i sum_j dA[i, j, m] qd_j
        dTdq = pin.computeCoriolisMatrix(model, data, qk, vk).T @ vk
        if geom.dA is not None:
            dTdq = dTdq + np.einsum("i,ijm,j->m", Im * (GA @ vk), geom.dA, vk)
        beta = tau[k] - pin.computeGeneralizedGravity(model, data, qk) + dTdq
        if k == 0:
            p0 = p
        else:
            # r = K_O [p - p(0) - int (tau - g + dT/dq + r)], the integral by Euler over the interval
            integral += (t[k] - t[k - 1]) * (beta + r_prev)
        r_prev = K * (p - p0 - integral)
        r[k] = r_prev
    e = -r / gamma
    return {m: (t, e[:, j]) for j, m in enumerate(ids)}


def momentum_rows(
    log: SampleLog, robot: RobotConfig, config: DetectorConfig
) -> tuple[list[tuple[float, ...]], list[ModuleSummary]]:
    """Residual rows (the log's row order, ``RESIDUAL_COLUMNS``) and per-module summaries, as ``detect_log``'s."""
    residuals = momentum_residuals(log, robot, config)
    rows: list[tuple[float, ...] | None] = [None] * len(log)
    summaries = []
    for m in robot.modules:
        s = config.settings_for(m.id)
        if s.rho_c is None:
            raise ConfigError("detector settings", [(f"modules.{m.id}.rho_c", "missing: calibrate the observer")])
        rule = Threshold(s.threshold, s.epsilon, s.t_c or 0.0, s.rho_c)
        theta = s.initial_estimate(m)
        t, e = residuals[m.id]
        tau_cmd = log.tau_cmd[log.rows_of(m.id)]
        module_rows: list[tuple[float, ...]] = []
        for k in range(t.size):
            thr = rule.rho(abs(e[k]), t[k] - t[0]) if k else rule.initial
            flag = bool(k > 0 and abs(e[k]) > thr)
            module_rows.append(
                (float(t[k]), m.id, float(e[k]), thr, flag, float(tau_cmd[k]), float(tau_cmd[k] - e[k]), *theta)
            )
        for i, row in zip(log.rows_of(m.id).tolist(), module_rows, strict=True):
            rows[i] = row
        summaries.append(summarize(m.id, module_rows, rule))
    return rows, summaries  # type: ignore[return-value]


def calibrate_momentum(
    logs: Sequence[SampleLog],
    robot: RobotConfig,
    base: DetectorConfig,
    margin: float = 1.5,
    time_margin: float = 1.2,
    steady_fraction: float = 0.25,
    settle_factor: float = 2.0,
    progress: Callable[[str], None] | None = None,
) -> DetectorConfig:
    """The observer's ``t_c`` and ``rho_c`` per module from fault-free logs, as ``mrr calibrate`` does the others'."""
    runs: dict[int, list[tuple[F64, F64]]] = {m.id: [] for m in robot.modules}
    for log in logs:
        for mid, (t, e) in momentum_residuals(log, robot, base).items():
            runs[mid].append((t - t[0], np.abs(e)))
    return calibrate_runs(
        runs,
        base,
        [log.path for log in logs],
        margin,
        time_margin,
        steady_fraction,
        settle_factor,
        progress=progress,
    )
