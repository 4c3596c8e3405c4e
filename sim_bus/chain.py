"""The simulated plant: a serial chain of joint modules (rotor + speed reducer + torque sensor + link).

Per module ``i`` (paper Fig. 1), with ``th_i`` the motor angle reflected to the joint
(rotor angle / ``gamma_i``) and ``q_i`` the link angle:

- joint torque sensor, a stiff spring-damper between reducer output and link, so
  ``tau_s`` is a function of the state (no algebraic loop through the friction)::

      tau_s_i = K_i (th_i - q_i) + D_i (thd_i - qd_i)                      [Nm, link side]

- rotor ``i`` spins about its joint axis ``z_i`` in the housing on link ``i - 1``; its axial
  angular velocity is ``w_i = gamma_i thd_i + sum_{j<i} (z_i . z_j) qd_j`` and its kinetic energy
  ``1/2 I_mi w_i^2``. Lagrange's equations of links and rotors together give, on the motor side,
  exactly eq (1)-(3) with the coupling of eq (13) and the module's true friction ``F_i`` (:mod:`sim_bus.truth`:
  eq (4)-(6) at the plant's parameters, the in-class truth, or a truth of the plant's own: LuGre, temperature,
  ripple)::

      I_mi gamma_i thdd_i + F_i(thd_i, tau_s_i) + delta_i + tau_s_i / gamma_i = u_i

  ``delta_i = I_mi [sum_{j<i} z_i.z_j qdd_j + sum_{k<j<i} z_i.(z_k x z_j) qd_k qd_j]``; and, on
  the link side, the rotors' reaction (the torque each rotor's spin-up takes from the link its
  housing sits on, and the gyroscopic terms of non-parallel axes)::

      H(q) qdd + C(q, qd) qd + g(q) = tau_s + tau_r,
      tau_r = -A^T (I_m w_dot) - A_dot^T (I_m w) + dT_rot/dq,     A_ij = z_i . z_j (j < i)

  with ``I_mi w_dot_i = u_i - F_i - tau_s_i / gamma_i`` from the motor side. Link side from
  pinocchio (ABA), built from the modules' ``link`` entries or from a URDF. :func:`energy` counts
  the same rotor energy, so without input, friction and damping the energy is conserved.

``chain_dynamics(t, x, u, params)`` is the plant in the ``f(t, x, u, params)`` form:
``x = [q, th, qd, thd]`` (4n), ``u`` the actuator torques (rotor side, after any
fault). :class:`ChainPlant` integrates it with semi-implicit Euler sub-steps, the friction evaluated at
each sub-step's predicted midpoint velocity (:func:`midpoint_velocities`: second order in its lag).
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
from mrr_contract.scenario import PlantConfig

from .truth import PlantTruth, _RunTorques, joint_truth

__all__ = [
    "ChainParams",
    "ChainPlant",
    "RotorGeometry",
    "accelerations",
    "axes_geometry",
    "build_chain",
    "carry",
    "chain_dynamics",
    "coupling_terms",
    "energy",
    "midpoint_velocities",
    "predicted_accelerations",
    "rotor_geometry",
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
        M: ``I_m gamma`` per module [kg m^2]; rotor_inertia, gear_ratio: the robot file's, or the truth's.
        theta: true friction ``(B, Fc, Fs, Ftau)`` per module at the reference temperature; g1, g2 per module.
        truth: the truth models of every module (:mod:`sim_bus.truth`), one run.
        link_inertias: each link's own inertia (pinocchio ``Inertia``), before any payload.
        fixed_geometry: the rotors' geometry when it does not depend on ``q`` (parallel axes), else ``None``.
        K, D: torque sensor stiffness [Nm/rad] and damping [Nm s/rad] per module.
        coupling: the rotors' coupling with the links, eq (13) and its reaction (off: each rotor turns as if
            its housing stood still, the module's model exactly: a scenario's ``plant.coupling``).
        friction: include the friction ``F_i`` (off only to check energy conservation).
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
    link_inertias: list[Any] = field(default_factory=list)
    fixed_geometry: RotorGeometry | None = None
    truth: PlantTruth | None = None
    _torques: _RunTorques | None = None

    @property
    def plant_truth(self) -> PlantTruth:
        """The truth models (every plant from :func:`build_chain` has them)."""
        assert self.truth is not None
        return self.truth

    @property
    def torques(self) -> _RunTorques:
        """The truth's friction and ripple on floats (:meth:`PlantTruth.rotor_torques_of`), made once."""
        if self._torques is None:
            self._torques = self.plant_truth.rotor_torques_of(0)
        return self._torques


def build_chain(
    robot: RobotConfig, coupling: bool = True, friction: bool = True, truth: PlantConfig | None = None
) -> ChainParams:
    """The plant of ``robot``: pinocchio link model from its modules' ``link`` entries, or from its URDF.

    With ``truth``, the plant's rotor inertias, friction and link masses are the robot file's times its
    factors (:class:`~mrr_contract.scenario.ModuleTruth`): the model error a detector faces; and each module's
    truth models are the robot file's ``realism``, then ``truth.realism``, then the module's own.

    Raises:
        ConfigError: the links, URDF or ``truth`` do not fit the robot, named.
    """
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
    ids = [m.id for m in mods]
    factors = (truth or PlantConfig()).modules
    unknown = sorted(set(factors) - set(ids))
    if unknown:
        raise ConfigError(
            robot.source, [(f"plant.modules.{m}", f"the robot has no module {m} (modules {ids})") for m in unknown]
        )
    rotor_inertia, theta, g1, g2 = [], [], [], []
    for k, m in enumerate(mods):
        f = factors.get(m.id)
        fr = m.friction
        if f is None:
            rotor_inertia.append(m.rotor_inertia)
            theta.append(fr.theta)
            g1.append(fr.g1)
            g2.append(fr.g2)
            continue
        s = f.friction
        rotor_inertia.append(m.rotor_inertia * f.rotor_inertia)
        theta.append((fr.B * s.B, fr.Fc * s.Fc, fr.Fs * s.Fs, fr.Ftau * s.Ftau))
        g1.append(fr.g1 * s.g1)
        g2.append(fr.g2 * s.g2)
        if f.link_mass != 1.0:
            own = model.inertias[k + 1]
            model.inertias[k + 1] = pin.Inertia(own.mass * f.link_mass, own.lever, own.inertia * f.link_mass)
    plant = truth or PlantConfig()
    joints = [
        joint_truth(
            theta[k], g1[k], g2[k], rotor_inertia[k] * m.gear_ratio, m.gear_ratio, plant.realism_of(m.id, robot.realism)
        )
        for k, m in enumerate(mods)
    ]
    params = ChainParams(
        n=len(mods),
        model=model,
        data=model.createData(),
        M=[inertia * m.gear_ratio for inertia, m in zip(rotor_inertia, mods, strict=True)],
        rotor_inertia=rotor_inertia,
        gear_ratio=[m.gear_ratio for m in mods],
        theta=theta,
        g1=g1,
        g2=g2,
        K=[m.torque_sensor.stiffness for m in mods],
        D=[m.torque_sensor.damping for m in mods],
        coupling=coupling,
        friction=friction,
        module_ids=ids,
        link_inertias=[pin.Inertia(model.inertias[k + 1]) for k in range(len(mods))],
        truth=PlantTruth([joints]),
    )
    q0 = pin.neutral(model)
    J = pin.computeJointJacobians(model, params.data, q0)
    # pinocchio gives a one-joint chain's 6 x 1 Jacobian as a vector
    Z = np.asarray(J).reshape(6, -1)[3:6, :].T
    parallel = bool(np.all(np.abs(np.cross(Z[:, None, :], Z[None, :, :])) < 1e-12))
    if parallel or len(mods) <= 2 or not coupling:
        # A is constant: rotations about parallel axes keep them parallel, and joint 1 turns z_2 about z_1,
        # which keeps z_2 . z_1; only from three non-parallel axes on does the geometry change with q
        params.fixed_geometry = _geometry(q0, params)
    return params


def carry(params: ChainParams, payloads: Sequence[Sequence[tuple[float, Sequence[float]]]]) -> None:
    """Set each link's inertia to its own plus its payloads: point masses ``(mass [kg], com [m])``, link frame."""
    pin = _PIN
    for k, masses in enumerate(payloads):
        inertia = pin.Inertia(params.link_inertias[k])
        for mass, com in masses:
            inertia = inertia + pin.Inertia(mass, np.asarray(com, dtype=float), np.zeros((3, 3)))
        params.model.inertias[k + 1] = inertia


@dataclass(frozen=True)
class LinkArrays:
    """The link side of a serial chain of revolute joints as plain arrays (what the compiled batch plant's
    articulated-body algorithm takes: :func:`sim_bus._plant_kernels.aba`).

    Attributes:
        R_place, p_place: each joint's placement in its parent's frame, (n, 3, 3) and (n, 3) [m].
        axis: each joint's unit axis in its own frame (n, 3).
        inertia: each body's spatial inertia in its joint's frame (n, 6, 6), pinocchio's ``Inertia.matrix()``.
        armature: each joint's armature (n,) [kg m^2]; gravity: (3,) [m/s^2].
    """

    R_place: NDArray[np.float64]
    p_place: NDArray[np.float64]
    axis: NDArray[np.float64]
    inertia: NDArray[np.float64]
    armature: NDArray[np.float64]
    gravity: NDArray[np.float64]


def link_arrays(p: ChainParams) -> LinkArrays | None:
    """The pinocchio model of ``p`` as :class:`LinkArrays`, or ``None`` when a joint is not a revolute one of one
    degree of freedom (the batch plant then steps the links with pinocchio itself)."""
    pin = _pinocchio()
    model = p.model
    if model.nq != p.n or model.nv != p.n or model.njoints != p.n + 1:
        return None
    data = model.createData()
    pin.computeJointJacobians(model, data, pin.neutral(model))
    axes = []
    for j in range(1, model.njoints):
        if model.joints[j].nv != 1 or model.joints[j].nq != 1:
            return None
        # S_j in the joint's own frame: a revolute joint's is (0, axis)
        S = np.asarray(pin.getJointJacobian(model, data, j, pin.ReferenceFrame.LOCAL))[:, j - 1]
        if np.any(np.abs(S[:3]) > 1e-12) or abs(float(np.linalg.norm(S[3:])) - 1.0) > 1e-12:
            return None
        axes.append(S[3:])
    placements = [model.jointPlacements[j] for j in range(1, model.njoints)]
    return LinkArrays(
        R_place=np.array([np.asarray(m.rotation) for m in placements]),
        p_place=np.array([np.asarray(m.translation) for m in placements]),
        axis=np.array(axes),
        inertia=link_inertia_matrices(p),
        armature=np.asarray(model.armature, dtype=np.float64).copy(),
        gravity=np.asarray(model.gravity.linear, dtype=np.float64).copy(),
    )


def link_inertia_matrices(p: ChainParams) -> NDArray[np.float64]:
    """Each body's spatial inertia (n, 6, 6) as the model holds it now (payloads included: :func:`carry`)."""
    return np.array([np.asarray(p.model.inertias[j].matrix()) for j in range(1, p.n + 1)])


@dataclass(frozen=True)
class RotorGeometry:
    """How the rotors' axes sit at one configuration (eq (13)'s coefficients and their derivatives).

    Attributes:
        A: ``A[i][j] = z_i . z_j`` for ``j < i``, else 0 (rotor ``i``'s axial velocity gets ``A[i][j] qd_j``).
        dA: ``dA[i, j, m] = d(z_i . z_j)/dq_m``, shape ``(n, n, n)``; ``None`` when it is zero everywhere
            (parallel axes, as the paper's planar arm: then no velocity terms).
    """

    A: list[list[float]]
    dA: NDArray[np.float64] | None


def rotor_geometry(q: Sequence[float] | F64, p: ChainParams) -> RotorGeometry:
    """The rotors' geometry at configuration ``q`` (none, all zeros, when ``p.coupling`` is off).

    The joint axes ``z`` in the base frame are the angular rows of pinocchio's joint Jacobian;
    ``z_i`` turns with the joints before it, ``dz_i/dq_m = z_m x z_i`` for ``m < i``. Axes that are all
    parallel stay so whatever ``q``: their geometry is computed once (:func:`build_chain`).
    """
    if p.fixed_geometry is not None:
        return p.fixed_geometry
    return _geometry(q, p)


def _geometry(q: Sequence[float] | F64, p: ChainParams) -> RotorGeometry:
    n = p.n
    if not p.coupling or n < 2:
        return RotorGeometry([[0.0] * n for _ in range(n)], None)
    pin = _pinocchio()
    J = pin.computeJointJacobians(p.model, p.data, np.asarray(q, dtype=float))
    A, dA = axes_geometry(np.asarray(J[3:6, :]).T[None])
    return RotorGeometry(A[0].tolist(), dA[0] if np.any(np.abs(dA) > 1e-12) else None)


def axes_geometry(Z: F64) -> tuple[F64, F64]:
    """Eq (13)'s coefficients of ``R`` chains from their joint axes ``Z`` ``(R, n, 3)`` (``z_j`` in the base frame).

    Returns ``A (R, n, n)``, ``A[r, i, j] = z_i . z_j`` for ``j < i`` (else 0), and its derivatives
    ``dA (R, n, n, n)``, ``dA[r, i, j, m] = d(z_i . z_j)/dq_m``. With ``dz_k/dq_m = z_m x z_k`` for ``m < k``,
    ``d(z_i . z_j)/dq_m = (z_m x z_i) . z_j [m < i] + z_i . (z_m x z_j) [m < j]``; both terms are the triple
    product ``z_m . (z_i x z_j)``, with opposite signs, so for ``j < i`` only ``j < m < i`` is left.
    """
    R, n, _ = Z.shape
    below = _BELOW.get(n)
    if below is None:
        below = _BELOW[n] = np.tril(np.ones((n, n)), -1)
    A = (Z @ np.transpose(Z, (0, 2, 1))) * below
    dA = np.zeros((R, n, n, n))
    idx = _BETWEEN.get(n)
    if idx is None:
        triples = [(i, j, m) for i in range(n) for j in range(i) for m in range(j + 1, i)]
        columns = np.array(triples, dtype=np.intp).reshape(-1, 3).T
        idx = _BETWEEN[n] = (columns[0], columns[1], columns[2])
    i, j, m = idx
    if i.size:
        zi, zj, zm = Z[:, i], Z[:, j], Z[:, m]
        # z_m . (z_i x z_j), written out (np.cross costs more than the products on arrays this small)
        dA[:, i, j, m] = (
            zm[..., 0] * (zi[..., 1] * zj[..., 2] - zi[..., 2] * zj[..., 1])
            + zm[..., 1] * (zi[..., 2] * zj[..., 0] - zi[..., 0] * zj[..., 2])
            + zm[..., 2] * (zi[..., 0] * zj[..., 1] - zi[..., 1] * zj[..., 0])
        )
    return A, dA


# strictly lower triangular masks, and the (i, j, m) with j < m < i, by chain length
_BELOW: dict[int, F64] = {}
_BETWEEN: dict[int, tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]] = {}


def coupling_terms(q: Sequence[float], qd: Sequence[float], p: ChainParams) -> tuple[list[list[float]], list[float]]:
    """Eq (13) at ``(q, qd)``: ``C[i][j] = I_mi z_i.z_j`` (j < i) and the velocity part ``dv[i]``, so that
    ``delta_i = sum_j C[i][j] qdd_j + dv[i]``."""
    geom = rotor_geometry(q, p)
    Im = p.rotor_inertia
    C = [[Im[i] * a for a in row] for i, row in enumerate(geom.A)]
    if geom.dA is None:
        return C, [0.0] * p.n
    qdv = np.asarray(qd, dtype=float)
    # (A_dot qd)_i = sum_{j, m} dA[i, j, m] qd_m qd_j
    dv = np.asarray(Im) * np.einsum("ijm,m,j->i", geom.dA, qdv, qdv)
    return C, dv.tolist()


def sensor_torques(
    q: Sequence[float], th: Sequence[float], qd: Sequence[float], thd: Sequence[float], p: ChainParams
) -> list[float]:
    """The torque sensors' true torques [Nm, link side]: ``K (th - q) + D (thd - qd)``."""
    return [p.K[i] * (th[i] - q[i]) + p.D[i] * (thd[i] - qd[i]) for i in range(p.n)]


def stateless_friction(p: ChainParams, th: list[float], thd: list[float], tau_s: list[float]) -> list[float]:
    """The rotors' friction and ripple at one state [Nm], for truths without a state of their own.

    Raises:
        ValueError: a module's friction is LuGre, whose bristles are a state (:class:`ChainPlant` keeps it).
    """
    if p.plant_truth.any_lugre:
        raise ValueError("LuGre friction has a state of its own (the bristles): step it with ChainPlant")
    return p.torques([0.0] * p.n, th, thd, tau_s, 1.0)


def accelerations(
    q: list[float],
    th: list[float],
    qd: list[float],
    thd: list[float],
    u: Sequence[float],
    p: ChainParams,
    geom: RotorGeometry,
    friction: Sequence[float] | None = None,
) -> tuple[list[float], list[float], list[float]]:
    """Link and motor accelerations and the sensor torques at one state (``geom`` from :func:`rotor_geometry`).

    ``u`` is what the actuators deliver [Nm]; ``friction`` each rotor's friction and ripple [Nm] (default:
    :func:`stateless_friction` at this state).
    """
    pin = _PIN
    n = p.n
    Im, gamma = p.rotor_inertia, p.gear_ratio
    A = geom.A
    tau_s = sensor_torques(q, th, qd, thd, p)
    # the net axial torque on each rotor, I_m w_dot = u - F - tau_s / gamma, eq (1)-(3) with the true friction
    if p.friction:
        F = stateless_friction(p, th, thd, tau_s) if friction is None else friction
        spin = [u[i] - F[i] - tau_s[i] / gamma[i] for i in range(n)]
    else:
        spin = [u[i] - tau_s[i] / gamma[i] for i in range(n)]
    # the rotors' reaction on the links: -A^T (I_m w_dot), and the velocity terms of non-parallel axes
    tau_link = list(tau_s)
    for i in range(1, n):
        Ai, si = A[i], spin[i]
        for j in range(i):
            tau_link[j] -= Ai[j] * si
    Adot_qd = [0.0] * n
    if geom.dA is not None:
        qdv = np.asarray(qd)
        Adot = np.einsum("ijm,m->ij", geom.dA, qdv)
        w = np.asarray(gamma) * np.asarray(thd) + np.asarray(A) @ qdv
        Iw = np.asarray(Im) * w
        # -A_dot^T (I_m w) + dT_rot/dq, dT_rot/dq_m = sum_i I_mi w_i sum_j dA[i, j, m] qd_j
        extra = (-Adot.T @ Iw + np.einsum("i,ijm,j->m", Iw, geom.dA, qdv)).tolist()
        tau_link = [tau_link[j] + extra[j] for j in range(n)]
        Adot_qd = (Adot @ qdv).tolist()
    # link side: H(q) qdd + C(q, qd) qd + g(q) = tau_s + tau_r
    qdd = pin.aba(p.model, p.data, np.array(q), np.array(qd), np.array(tau_link)).tolist()
    # motor side, eq (1)-(3), (13): gamma thdd = w_dot - A qdd - A_dot qd
    thdd = [0.0] * n
    for i in range(n):
        acc = spin[i] / Im[i] - Adot_qd[i]
        Ai = A[i]
        for j in range(i):
            acc -= Ai[j] * qdd[j]
        thdd[i] = acc / gamma[i]
    return qdd, thdd, tau_s


def chain_dynamics(t: float, x: Sequence[float], u: Sequence[float], params: ChainParams) -> list[float]:
    """The plant as ``xdot = f(t, x, u, params)``, ``x = [q, th, qd, thd]``, ``u`` actuator torques [Nm]."""
    n = params.n
    q, th, qd, thd = (list(x[k * n : (k + 1) * n]) for k in range(4))
    qdd, thdd, _ = accelerations(q, th, qd, thd, u, params, rotor_geometry(q, params))
    return qd + thd + qdd + thdd


def energy(x: Sequence[float], params: ChainParams) -> float:
    """Kinetic + potential energy of links and rotors and the springs' energy [J]."""
    pin = _pinocchio()
    n = params.n
    q, th, qd, thd = (np.asarray(x[k * n : (k + 1) * n], dtype=float) for k in range(4))
    links = float(pin.computeKineticEnergy(params.model, params.data, q, qd))
    links += float(pin.computePotentialEnergy(params.model, params.data, q))
    # rotor kinetic energy: 1/2 I_m w^2 with the axial velocity w = gamma thd + A qd
    w = np.asarray(params.gear_ratio) * thd + np.asarray(rotor_geometry(q, params).A) @ qd
    rotors = float(0.5 * np.sum(np.asarray(params.rotor_inertia) * w * w))
    springs = sum(0.5 * params.K[i] * float(th[i] - q[i]) ** 2 for i in range(n))
    return links + rotors + springs


def predicted_accelerations(
    thdd_prev: Sequence[float],
    u_prev: Sequence[float] | None,
    u: Sequence[float],
    Im: Sequence[float],
    gamma: Sequence[float],
) -> list[float]:
    """The motor accelerations the first sub-step of a sample starts from [rad/s^2]: the last sub-step's,
    plus the step of the delivered torque at the sample, ``(u - u_prev) / (I_m gamma)`` (the rotors' own
    response; their coupling's share of it is left out, second order).

    Args:
        thdd_prev: the last sub-step's motor accelerations [rad/s^2] (0 at the start).
        u_prev: the torques delivered over the last sample [Nm] (``None`` at the start).
        u: the torques delivered over this sample [Nm].
        Im: rotor inertias [kg m^2]; gamma: gear ratios.
    """
    if u_prev is None:
        return list(thdd_prev)
    return [thdd_prev[i] + (u[i] - u_prev[i]) / (Im[i] * gamma[i]) for i in range(len(u))]


def midpoint_velocities(thd: Sequence[float], thdd: Sequence[float], h: float) -> list[float]:
    """The motor velocities at a sub-step's middle [rad/s], predicted as ``thd + h/2 thdd``.

    Semi-implicit Euler keeps the velocities half a sub-step behind the positions; friction evaluated at
    ``thd`` itself lags the velocity by ``h/2``, and its viscous part ``B thd`` then reads as an inertia
    ``B h / 2`` too small (0.9 % of the two-link arm's ``M`` at 4 sub-steps, 0.2 % at 16: measured).
    At the predicted midpoint the lag is second order in ``h``.
    """
    return [thd[i] + 0.5 * h * thdd[i] for i in range(len(thd))]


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
        t0: the time of ``x0`` [s] (the truth's temperature follows it).

    Attributes:
        z: LuGre's bristle deflection per module [rad] (0 where the friction is eq (4)).
    """

    def __init__(self, params: ChainParams, x0: Sequence[float], substeps: int = 4, t0: float = 0.0) -> None:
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
        self.last_thd_friction = list(self.thd)
        # the last sub-step's motor accelerations and delivered torques: the friction's velocity predictor
        self._thdd_prev = [0.0] * n
        self._u_prev: list[float] | None = None
        self.at(t0)
        truth = params.plant_truth
        self.z = truth.initial_z(np.asarray([self.thd]), np.asarray([self.tau_s()]))[0].tolist()

    @property
    def truth(self) -> PlantTruth:
        return self.p.plant_truth

    @property
    def x(self) -> list[float]:
        """The state ``[q, th, qd, thd]``."""
        return self.q + self.th + self.qd + self.thd

    def at(self, t: float) -> None:
        """Sample time ``t`` [s]: the truth's temperature-dependent values, for the measurement and the next advance."""
        truth = self.truth
        if not truth.in_class:
            truth.at(t)
            if truth.thermal:
                self.p.torques.refresh()

    def tau_s(self) -> list[float]:
        """Torque sensor readings (true values) [Nm]."""
        return sensor_torques(self.q, self.th, self.qd, self.thd, self.p)

    def advance(self, u: Sequence[float], dt: float) -> None:
        """Advance by ``dt`` [s] with the actuators driven to ``u`` [Nm] (they deliver ``k(T) u``: sim_bus.truth)."""
        p = self.p
        n = p.n
        h = dt / self.substeps
        q, th, qd, thd, z = self.q, self.th, self.qd, self.thd, self.z
        truth = p.plant_truth
        if not truth.in_class:
            u = (truth.k_t[0] * np.asarray(u, dtype=float)).tolist()
        u = list(map(float, u))
        torques = p.torques
        # the axes change little over one sample: their geometry is evaluated once per call
        geom = rotor_geometry(q, p)
        a = predicted_accelerations(self._thdd_prev, self._u_prev, u, p.rotor_inertia, p.gear_ratio)
        for s in range(self.substeps):
            # the friction at the sub-step's midpoint velocity, thd + h/2 thdd (midpoint_velocities)
            thd_mid = midpoint_velocities(thd, a, h)
            F = torques(z, th, thd_mid, sensor_torques(q, th, qd, thd, p), h) if p.friction else None
            qdd, thdd, _ = accelerations(q, th, qd, thd, u, p, geom, F)
            a = thdd
            if s == 0:
                self.last_qdd, self.last_thdd, self.last_thd_friction = qdd, thdd, thd_mid
            for i in range(n):
                # semi-implicit Euler: velocities first, positions with the new velocities
                qd[i] += h * qdd[i]
                thd[i] += h * thdd[i]
                q[i] += h * qd[i]
                th[i] += h * thd[i]
        self._thdd_prev, self._u_prev = a, u
