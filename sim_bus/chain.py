"""The simulated plant: a serial chain of joint modules (rotor + speed reducer + torque sensor + link).

Per module ``i`` (paper Fig. 1), with ``th_i`` the motor angle reflected to the joint
(rotor angle / ``gamma_i``) and ``q_i`` the link angle:

- joint torque sensor, a stiff spring-damper between reducer output and link, so
  ``tau_s`` is a function of the state (no algebraic loop through the friction)::

      tau_s_i = K_i (th_i - q_i) + D_i (thd_i - qd_i)                      [Nm, link side]

- motor side, exactly eq (1)-(3) with the coupling of eq (13) and the friction of
  eq (4)-(6) at the module's true parameters::

      I_mi gamma_i thdd_i + F_i(thd_i, tau_s_i) + delta_i + tau_s_i / gamma_i = u_i

  ``delta_i = I_mi [sum_{j<i} z_i.z_j qdd_j + sum_{k<j<i} z_i.(z_k x z_j) qd_k qd_j]``
  with the joint axes ``z`` in the base frame (rotor axis = joint axis);
- link side: rigid-body dynamics from pinocchio, ``H(q) qdd + C(q, qd) qd + g(q) = tau_s``,
  built from the modules' ``link`` entries or from a URDF.

The rotors' reaction on the links is left out (``I_m`` is ~1e-5 of the link inertia
here), so the coupling acts one way; :func:`energy` is exact only with
``coupling=False``, and the tests bound the difference.

``chain_dynamics(t, x, u, params)`` is the plant in the ``f(t, x, u, params)`` form:
``x = [q, th, qd, thd]`` (4n), ``u`` the actuator torques (rotor side, after any
fault). :class:`ChainPlant` integrates it with semi-implicit Euler sub-steps.
pinocchio is imported here only, so ``module_agent`` and ``supervisor`` never load it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrr_contract.config import RobotConfig
from mrr_contract.errors import ConfigError
from mrr_contract.friction import friction

__all__ = [
    "ChainParams",
    "ChainPlant",
    "build_chain",
    "chain_dynamics",
    "coupling_terms",
    "energy",
    "stable_substeps",
]

F64 = NDArray[np.float64]
_PIN: Any = None  # pinocchio, set by build_chain (which every plant starts from)


def _pinocchio() -> Any:
    try:
        import pinocchio  # noqa: PLC0415 - optional dependency, loaded only by the plant
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ConfigError(
            "sim_bus", [("", "the simulated plant needs pinocchio: pip install 'mrr-fdi[sim]' (PyPI package 'pin')")]
        ) from exc
    return pinocchio


@dataclass
class ChainParams:
    """Everything :func:`chain_dynamics` needs; built by :func:`build_chain`.

    Attributes:
        n: number of modules.
        model, data: the pinocchio model of the link side and its workspace.
        M: ``I_m gamma`` per module [kg m^2]; rotor_inertia, gear_ratio as in the robot file.
        theta: true friction ``(B, Fc, Fs, Ftau)`` per module; g1, g2 per module.
        K, D: torque sensor stiffness [Nm/rad] and damping [Nm s/rad] per module.
        coupling: include ``delta_i`` of eq (13) (off only to check energy bookkeeping).
        friction: include ``F_i`` of eq (4) (off only to check energy conservation).
    """

    n: int
    model: Any
    data: Any
    M: list[float]
    rotor_inertia: list[float]
    gear_ratio: list[float]
    theta: list[tuple[float, float, float, float]]
    g1: list[float]
    g2: list[float]
    K: list[float]
    D: list[float]
    coupling: bool = True
    friction: bool = True
    module_ids: list[int] = field(default_factory=list)


def build_chain(robot: RobotConfig, coupling: bool = True, friction: bool = True) -> ChainParams:
    """The plant of ``robot``: pinocchio link model from its modules' ``link`` entries, or from its URDF."""
    global _PIN  # noqa: PLW0603 - the optional module, imported once
    pin = _PIN = _pinocchio()
    mods = robot.modules
    if robot.urdf is not None:
        try:
            model = pin.buildModelFromUrdf(robot.urdf)
        except Exception as exc:  # pinocchio raises bare ValueError/RuntimeError
            raise ConfigError(robot.urdf, [("urdf", f"cannot build a model: {exc}")]) from exc
        if model.nq != len(mods) or model.nv != len(mods):
            raise ConfigError(
                robot.urdf, [("urdf", f"has {model.nv} degrees of freedom; the robot file has {len(mods)} modules")]
            )
        # a serial chain, joint j on joint j - 1, each turning about its module's joint_axis
        parents = [int(model.parents[j]) for j in range(1, model.njoints)]
        if parents != list(range(len(mods))):
            raise ConfigError(robot.urdf, [("urdf", f"is not a serial chain (joint parents {parents})")])
        data = model.createData()
        J = pin.computeJointJacobians(model, data, pin.neutral(model))
        for k, m in enumerate(mods):
            axis = np.asarray(J[3:6, k]).ravel()
            if not np.allclose(axis, m.unit_axis, atol=1e-9):
                raise ConfigError(
                    robot.source,
                    [
                        (
                            f"modules.{k}.joint_axis",
                            f"is {list(m.unit_axis)} but the URDF's joint {k + 1} turns about {axis.tolist()}",
                        )
                    ],
                )
    else:
        missing = [k for k, m in enumerate(mods) if m.link is None]
        if missing:
            raise ConfigError(
                robot.source,
                [
                    (
                        f"modules.{k}.link",
                        "needed by the simulated plant (mass, com, inertia, child_offset) or give a urdf",
                    )
                    for k in missing
                ],
            )
        model = pin.Model()
        parent = 0
        placement = pin.SE3.Identity()
        for m in mods:
            assert m.link is not None
            joint = pin.JointModelRevoluteUnaligned(np.asarray(m.unit_axis, dtype=float))
            jid = model.addJoint(parent, joint, placement, f"module_{m.id}")
            inertia = pin.Inertia(m.link.mass, np.asarray(m.link.com, dtype=float), np.diag(m.link.inertia))
            model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
            placement = pin.SE3(np.eye(3), np.asarray(m.link.child_offset, dtype=float))
            parent = jid
    model.gravity.linear = np.asarray(robot.gravity, dtype=float)
    return ChainParams(
        n=len(mods),
        model=model,
        data=model.createData(),
        M=[m.rotor_inertia * m.gear_ratio for m in mods],
        rotor_inertia=[m.rotor_inertia for m in mods],
        gear_ratio=[m.gear_ratio for m in mods],
        theta=[m.friction.theta for m in mods],
        g1=[m.friction.g1 for m in mods],
        g2=[m.friction.g2 for m in mods],
        K=[m.torque_sensor.stiffness for m in mods],
        D=[m.torque_sensor.damping for m in mods],
        coupling=coupling,
        friction=friction,
        module_ids=[m.id for m in mods],
    )


def coupling_terms(q: Sequence[float], qd: Sequence[float], p: ChainParams) -> tuple[list[list[float]], list[float]]:
    """Eq (13) at configuration ``q``: ``C[i][j] = I_mi z_i.z_j`` (j < i) and the velocity part ``dv[i]``.

    The joint axes ``z`` in the base frame are the angular rows of pinocchio's joint Jacobian.
    """
    pin = _pinocchio()
    J = pin.computeJointJacobians(p.model, p.data, np.asarray(q, dtype=float))
    Z = np.asarray(J[3:6, :]).T  # (n, 3): z_j
    n = p.n
    Im = np.asarray(p.rotor_inertia)
    # C[i, j] = I_mi z_i . z_j below the diagonal
    C = np.tril(Im[:, None] * (Z @ Z.T), -1)
    dv = np.zeros(n)
    if n >= 3:
        qdv = np.asarray(qd, dtype=float)
        # T[i, k, j] = z_i . (z_k x z_j), summed over k < j < i with qd_k qd_j
        T = np.einsum("id,kjd->ikj", Z, np.cross(Z[:, None, :], Z[None, :, :]))
        dv = Im * np.einsum("ikj,k,j->i", T * _order_mask(n), qdv, qdv)
    return C.tolist(), dv.tolist()


def _order_mask(n: int) -> NDArray[np.float64]:
    """``mask[i, k, j] = 1`` where ``k < j < i`` (the double sum of eq (13))."""
    i, k, j = np.indices((n, n, n))
    mask: NDArray[np.float64] = ((k < j) & (j < i)).astype(np.float64)
    return mask


def accelerations(
    q: list[float],
    th: list[float],
    qd: list[float],
    thd: list[float],
    u: Sequence[float],
    p: ChainParams,
    C: list[list[float]],
    dv: list[float],
) -> tuple[list[float], list[float], list[float]]:
    """Link and motor accelerations and the sensor torques at one state (``C``, ``dv`` from :func:`coupling_terms`)."""
    pin = _PIN
    n = p.n
    K, D = p.K, p.D
    tau_s = [K[i] * (th[i] - q[i]) + D[i] * (thd[i] - qd[i]) for i in range(n)]
    # link side: H(q) qdd + C(q, qd) qd + g(q) = tau_s
    qdd = pin.aba(p.model, p.data, np.array(q), np.array(qd), np.array(tau_s)).tolist()
    thdd = [0.0] * n
    for i in range(n):
        delta = 0.0
        if p.coupling:
            Ci = C[i]
            for j in range(i):
                delta += Ci[j] * qdd[j]
            delta += dv[i]
        # eq (4)-(6) at the module's true parameters
        F = friction(thd[i], tau_s[i], p.theta[i], p.g1[i], p.g2[i]) if p.friction else 0.0
        # eq (1)-(3): I_m gamma thdd + F + delta + tau_s / gamma = u
        thdd[i] = (u[i] - F - delta - tau_s[i] / p.gear_ratio[i]) / p.M[i]
    return qdd, thdd, tau_s


def chain_dynamics(t: float, x: Sequence[float], u: Sequence[float], params: ChainParams) -> list[float]:
    """The plant as ``xdot = f(t, x, u, params)``, ``x = [q, th, qd, thd]``, ``u`` actuator torques [Nm]."""
    n = params.n
    q, th, qd, thd = (list(x[k * n : (k + 1) * n]) for k in range(4))
    C, dv = coupling_terms(q, qd, params)
    qdd, thdd, _ = accelerations(q, th, qd, thd, u, params, C, dv)
    return qd + thd + qdd + thdd


def energy(x: Sequence[float], params: ChainParams) -> float:
    """Kinetic + potential energy of links and rotors and the springs' energy [J] (rotors spin about fixed axes)."""
    pin = _pinocchio()
    n = params.n
    q, th, qd, thd = (np.asarray(x[k * n : (k + 1) * n], dtype=float) for k in range(4))
    links = float(pin.computeKineticEnergy(params.model, params.data, q, qd))
    links += float(pin.computePotentialEnergy(params.model, params.data, q))
    # rotor kinetic energy, joint side: 1/2 I_m gamma^2 thd^2
    rotors = sum(0.5 * params.M[i] * params.gear_ratio[i] * float(thd[i]) ** 2 for i in range(n))
    springs = sum(0.5 * params.K[i] * float(th[i] - q[i]) ** 2 for i in range(n))
    return links + rotors + springs


def stable_substeps(params: ChainParams, q: Sequence[float], dt: float, margin: float = 0.3) -> int:
    """Sub-steps per ``dt`` that keep semi-implicit Euler well inside its stability limit at ``q``.

    The fastest modes are the torque-sensor springs between the rotors (``I_m gamma^2``,
    joint side) and the links (``1 / (H^-1)_ii``); both the spring frequency and the
    damper's rate ``D (1/J_m + (H^-1)_ii)`` must stay below ``margin / h``.
    """
    pin = _pinocchio()
    H = pin.crba(params.model, params.data, np.asarray(q, dtype=float))
    H = np.triu(H) + np.triu(H, 1).T  # crba fills the upper triangle
    Hinv = np.linalg.inv(H)
    fastest = 0.0
    for i in range(params.n):
        inv_j = 1.0 / (params.M[i] * params.gear_ratio[i]) + float(Hinv[i, i])
        fastest = max(fastest, math.sqrt(params.K[i] * inv_j), params.D[i] * inv_j)
    return max(1, math.ceil(dt * fastest / margin))


class ChainPlant:
    """The chain's state, advanced by semi-implicit Euler sub-steps with the actuator torques held.

    Args:
        params: from :func:`build_chain`.
        x0: initial state ``[q, th, qd, thd]``.
        substeps: sub-steps per :meth:`advance` call (the spring and the friction need them).
    """

    def __init__(self, params: ChainParams, x0: Sequence[float], substeps: int = 4) -> None:
        if len(x0) != 4 * params.n:
            raise ValueError(f"x0 has {len(x0)} entries, expected {4 * params.n}")
        if substeps < 1:
            raise ValueError("substeps must be >= 1")
        self.p = params
        n = params.n
        self.q, self.th, self.qd, self.thd = (list(map(float, x0[k * n : (k + 1) * n])) for k in range(4))
        self.substeps = substeps
        self.last_thdd = [0.0] * n
        self.last_qdd = [0.0] * n

    @property
    def x(self) -> list[float]:
        """The state ``[q, th, qd, thd]``."""
        return self.q + self.th + self.qd + self.thd

    def tau_s(self) -> list[float]:
        """Torque sensor readings (true values) [Nm]."""
        p = self.p
        return [p.K[i] * (self.th[i] - self.q[i]) + p.D[i] * (self.thd[i] - self.qd[i]) for i in range(p.n)]

    def advance(self, u: Sequence[float], dt: float) -> None:
        """Advance by ``dt`` [s] with actuator torques ``u`` [Nm] held."""
        p = self.p
        n = p.n
        h = dt / self.substeps
        q, th, qd, thd = self.q, self.th, self.qd, self.thd
        # axes change little over one sample: eq (13)'s coefficients are evaluated once per call
        C, dv = coupling_terms(q, qd, p) if p.coupling and n >= 2 else ([[0.0] * n for _ in range(n)], [0.0] * n)
        for s in range(self.substeps):
            qdd, thdd, _ = accelerations(q, th, qd, thd, u, p, C, dv)
            if s == 0:
                self.last_qdd, self.last_thdd = qdd, thdd
            for i in range(n):
                # semi-implicit Euler: velocities first, positions with the new velocities
                qd[i] += h * qdd[i]
                thd[i] += h * thdd[i]
                q[i] += h * qd[i]
                th[i] += h * thd[i]
