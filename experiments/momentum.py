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
from sim_bus.chain import ChainParams, axes_geometry, build_chain

__all__ = ["calibrate_momentum", "momentum_residuals", "momentum_rows", "observer_friction", "observer_residuals"]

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
    ids = [m.id for m in robot.modules]
    missing = [m for m in log.module_ids if m not in ids]
    if missing or sorted(log.module_ids) != sorted(ids):
        raise ConfigError(
            f"robot {robot.name!r}", [("modules", f"the log has modules {log.module_ids}, the robot {ids}")]
        )
    cols = _instants(log, ids)
    settings = [config.settings_for(m) for m in ids]
    K = settings[0].observer_gain
    theta = observer_friction(robot, config)
    e = observer_residuals(
        build_chain(robot),
        theta,
        K,
        cols["t"][:, None, None],
        *(cols[name][:, None, :] for name in ("q", "qd", "tau_cmd", "tau_s")),
    )[:, 0, :]
    return {m: (cols["t"], e[:, j]) for j, m in enumerate(ids)}


def observer_friction(robot: RobotConfig, config: DetectorConfig) -> F64:
    """Each module's friction model for the observer: its settings' ``theta_hat(0)`` (not adapted), ``(n, 4)``."""
    return np.array(
        [detector_params(config.settings_for(m.id), m, t_c=0.0, rho_c=1.0).theta_hat0 for m in robot.modules]
    )


def observer_residuals(
    chain: ChainParams, theta: F64, K: float, t: F64, q: F64, qd: F64, tau_cmd: F64, tau_s: F64
) -> F64:
    """The observer's ``e = -r / gamma`` [Nm, rotor side] of ``R`` runs at once, ``(T, R, n)``.

    Args:
        chain: the robot file's model (:func:`~sim_bus.chain.build_chain` without a truth): what the observer knows.
        theta: each module's friction ``(B, Fc, Fs, Ftau)``, ``(n, 4)``; ``g1``, ``g2`` are the chain's.
        K: the observer gain ``K_O`` [1/s].
        t: sample times ``(T, 1, 1)`` or ``(T, R, n)`` [s]; q, qd, tau_cmd, tau_s: ``(T, R, n)``, every module
            at every instant.
    """
    import pinocchio as pin  # noqa: PLC0415 - the sim extra's, as the plant's

    T, R, n = q.shape
    model, data = chain.model, chain.data
    gamma = np.array(chain.gear_ratio)
    Im = np.array(chain.rotor_inertia)
    t_col = np.broadcast_to(t, q.shape)[:, 0, 0]
    # the model's actuator torque, joint side: gamma (tau_cmd - F(qd, tau_s)) at the given friction
    F = friction_torque(qd, tau_s, theta.T, np.array(chain.g1), np.array(chain.g2))
    tau = gamma * (tau_cmd - F)
    fixed = chain.fixed_geometry
    G = np.diag(gamma)
    H = np.empty((R, n, n))
    coriolis_T_qd, grav, Z = np.empty((R, n)), np.empty((R, n)), np.empty((R, n, 3))
    r_out = np.empty((T, R, n))
    integral = np.zeros((R, n))
    p0 = np.zeros((R, n))
    r_prev = np.zeros((R, n))
    for k in range(T):
        qk, vk = q[k], qd[k]
        for r in range(R):
            H[r] = pin.crba(model, data, qk[r])
            # dT/dq of the links: C(q, qd)^T qd
            coriolis_T_qd[r] = pin.computeCoriolisMatrix(model, data, qk[r], vk[r]).T @ vk[r]
            grav[r] = pin.computeGeneralizedGravity(model, data, qk[r])
            if fixed is None:
                Z[r] = np.asarray(pin.computeJointJacobians(model, data, qk[r])[3:6, :]).T
        H = np.triu(H) + np.transpose(np.triu(H, 1), (0, 2, 1))  # crba fills the upper triangle
        if fixed is not None:
            GA = np.broadcast_to(G + np.asarray(fixed.A), (R, n, n))
            dA = None if fixed.dA is None else np.broadcast_to(fixed.dA, (R, n, n, n))
        else:
            A, dA = axes_geometry(Z)
            GA = G + A
        # p = M(q) qd, M = H + (G + A)^T I_m (G + A)
        w = (GA @ vk[:, :, None])[:, :, 0]
        p = (H @ vk[:, :, None])[:, :, 0] + (np.transpose(GA, (0, 2, 1)) @ (Im * w)[:, :, None])[:, :, 0]
        dTdq = coriolis_T_qd
        if dA is not None:
            # the rotors' gyroscopic part: sum_i I_mi w_i sum_j dA[i, j, m] qd_j
            dTdq = dTdq + np.einsum("ri,rijm,rj->rm", Im * w, dA, vk)
        beta = tau[k] - grav + dTdq
        if k == 0:
            p0 = p
        else:
            # r = K_O [p - p(0) - int (tau - g + dT/dq + r)], the integral by Euler over the interval
            integral = integral + (t_col[k] - t_col[k - 1]) * (beta + r_prev)
        r_prev = K * (p - p0 - integral)
        r_out[k] = r_prev
    out: F64 = -r_out / gamma
    return out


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
    tail_hours: float | None = None,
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
        tail_hours=tail_hours,
    )
