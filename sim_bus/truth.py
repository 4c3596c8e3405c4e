"""The simulated plant's own truth: friction, actuator and sensor models written apart from the detector's.

The detector, the controllers and :mod:`mrr_contract.friction` share eq (4)-(6). The plant must not: a
simulated truth computed by the model under test keeps every figure inside the model's class. This module
has the plant's own code for every truth (it imports no friction model; a test holds that), chosen by
:class:`mrr_contract.realism.RealismConfig`:

- **eq (4)-(6)**, written here again, as the in-class contrast: ``F = B v + (Fc g_L(tau_s) + Fs exp(-Ftau
  v^2)) sgn(v)``, ``g_L = 1 + g1 |tau_s| + g2 tau_s^2``;
- **LuGre** (Canudas de Wit et al. 1995) with a Stribeck curve of its own shape:
  ``g(v) = Fc g_L(tau_s) + Fs exp(-|v / vs|^delta)``, ``dz/dt = v - sigma0 |v| z / g(v)``,
  ``F = sigma0 z + sigma1 dz/dt + B v``. Over a sub-step of length ``h`` at a held velocity the bristle
  equation is linear in ``z``: ``z`` relaxes exponentially toward ``z_ss = g(v) sgn(v) / sigma0`` at the rate
  ``sigma0 |v| / g(v)``, which is integrated exactly (explicit Euler is unstable at speed, where that rate is
  10^4/s and more); ``dz/dt`` is the sub-step's mean, ``(z_new - z) / h``. The micro-damping acts in presliding
  only, ``sigma1 exp(-(v / vs)^2)`` (Olsson et al. 1998, sec. 3.6): at speed ``dz/dt`` follows ``g(v)``, and
  through ``g_L(tau_s)`` it would feed back the load's derivative;
- **temperature**: ``dT(t) = op + (start - op) exp(-t / tau) + A sin(w t + phi)`` [K]; ``B exp(-c_B dT)``,
  ``Fc, Fs exp(-c_C dT)``, the torque constant ``k (1 + c_k dT)``, the sensor's offset ``+ c_o dT``;
- **ripple**: ``Fc (a_wg sin(2 gamma q + phi_wg) + a_out sin(q + phi_out))`` on the rotor side, ``q`` the motor
  angle at the joint (the wave generator turns ``gamma`` times as fast);
- **sensors**: ``tau_s`` read as ``gain tau_s + offset(t)``; ``q`` as the motor encoder's count and ``qd`` as
  the difference of two counts over the sample interval; stamps with jitter, samples lost (:meth:`timing`).

Units: velocities at the joint [rad/s], torques on the rotor side [Nm] (``tau_s`` link side), as in eq (1)-(4).
Two forms of the per-sub-step torques: Python floats for one run (:class:`~sim_bus.chain.ChainPlant`) and
numpy arrays for many (:mod:`sim_bus.batch`), held equal by a test; the per-sample parts are arrays only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrr_contract.realism import RealismConfig

__all__ = [
    "JointTruth",
    "PlantTruth",
    "friction_eq4",
    "friction_eq4_array",
    "joint_truth",
    "lugre",
    "lugre_array",
    "lugre_steady_state",
    "ripple",
    "ripple_array",
]

F64 = NDArray[np.float64]
_exp, _sin = math.exp, math.sin
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class JointTruth:
    """One module's truth in one run, in absolute values (:func:`joint_truth` builds it from the configs).

    Attributes:
        B, Fc, Fs, Ftau, g1, g2: eq (4)-(6)'s parameters at ``dT = 0`` (the plant's: the robot file's times the
            scenario's factors); LuGre takes ``B``, ``Fc``, ``Fs``, ``g1``, ``g2`` from them too.
        M: ``I_m gamma`` [kg m^2]; gear_ratio: ``gamma``.
        lugre: LuGre instead of eq (4); sigma0 [Nm/rad], sigma1 [Nm s/rad], vs [rad/s], delta: its constants.
        dT_start, dT_operating [K], warm_up [s], drift [K], drift_w [rad/s], drift_phase [rad]: the temperature;
        c_viscous, c_coulomb [1/K]: the friction's temperature coefficients.
        ripple_wg, ripple_out [Nm], phase_wg, phase_out [rad]: the drive's ripple.
        torque_constant, c_torque_constant [1/K]: the actuator's delivered share of its command.
        sensor_gain, sensor_offset [Nm], c_sensor_offset [Nm/K], sensor_drift [Nm/s]: the torque sensor.
        counts: motor encoder counts per revolution (0: no encoder, Gaussian velocity noise).
        jitter [s], drop: the stamps' jitter and the share of samples lost.
    """

    B: float
    Fc: float
    Fs: float
    Ftau: float
    g1: float
    g2: float
    M: float
    gear_ratio: float
    lugre: bool = False
    sigma0: float = 1.0
    sigma1: float = 0.0
    vs: float = 1.0
    delta: float = 2.0
    dT_start: float = 0.0
    dT_operating: float = 0.0
    warm_up: float = 600.0
    drift: float = 0.0
    drift_w: float = 0.0
    drift_phase: float = 0.0
    c_viscous: float = 0.0
    c_coulomb: float = 0.0
    ripple_wg: float = 0.0
    ripple_out: float = 0.0
    phase_wg: float = 0.0
    phase_out: float = 0.0
    torque_constant: float = 1.0
    c_torque_constant: float = 0.0
    sensor_gain: float = 1.0
    sensor_offset: float = 0.0
    c_sensor_offset: float = 0.0
    sensor_drift: float = 0.0
    counts: int = 0
    jitter: float = 0.0
    drop: float = 0.0


def joint_truth(
    theta: Sequence[float], g1: float, g2: float, M: float, gear_ratio: float, realism: RealismConfig | None
) -> JointTruth:
    """One module's :class:`JointTruth`: eq (4)-(6)'s ``theta = (B, Fc, Fs, Ftau)``, ``g1``, ``g2`` at ``dT = 0``,
    ``M = I_m gamma`` [kg m^2], ``gamma``, and its truth models (none: the in-class truth)."""
    B, Fc, Fs, Ftau = (float(v) for v in theta)
    r = realism or RealismConfig()
    out: dict[str, Any] = {}
    if r.friction is not None and r.friction.model == "lugre":
        f = r.friction
        sigma0 = max(Fc, 1e-12) / f.presliding
        out |= {
            "lugre": True,
            "sigma0": sigma0,
            # a damping ratio of the presliding mode, M zdd = -sigma0 z - sigma1 zd
            "sigma1": 2.0 * f.damping * math.sqrt(sigma0 * M),
            "vs": f.stribeck_velocity if f.stribeck_velocity is not None else 1.0 / math.sqrt(max(Ftau, 1e-12)),
            "delta": f.stribeck_shape,
        }
    if (th := r.thermal) is not None:
        out |= {
            "dT_start": th.start,
            "dT_operating": th.operating,
            "warm_up": th.warm_up,
            "drift": th.drift,
            "drift_w": TWO_PI / th.drift_period,
            "drift_phase": th.drift_phase,
            "c_viscous": th.viscous,
            "c_coulomb": th.coulomb,
        }
    if (rp := r.ripple) is not None:
        out |= {
            "ripple_wg": rp.wave_generator * Fc,
            "ripple_out": rp.output * Fc,
            "phase_wg": rp.wave_generator_phase,
            "phase_out": rp.output_phase,
        }
    if (a := r.actuator) is not None:
        out |= {"torque_constant": a.torque_constant, "c_torque_constant": a.temperature}
    if (s := r.torque_sensor) is not None:
        out |= {
            "sensor_gain": s.gain,
            "sensor_offset": s.offset,
            "c_sensor_offset": s.temperature,
            "sensor_drift": s.drift / 3600.0,
        }
    if r.encoder is not None:
        out["counts"] = r.encoder.counts
    if (tm := r.timing) is not None:
        out |= {"jitter": tm.jitter, "drop": tm.drop}
    return JointTruth(B=B, Fc=Fc, Fs=Fs, Ftau=Ftau, g1=float(g1), g2=float(g2), M=M, gear_ratio=gear_ratio, **out)


# ---------------------------------------------------------------- the per-sub-step torques, on floats
def friction_eq4(v: float, tau_s: float, B: float, Fc: float, Fs: float, Ftau: float, g1: float, g2: float) -> float:
    """Eq (4)-(6), the plant's own: ``B v + (Fc g_L(tau_s) + Fs exp(-Ftau v^2)) sgn(v)`` [Nm, rotor side]."""
    s = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
    a = abs(tau_s)
    return B * v + (Fc * (1.0 + g1 * a + g2 * a * a) + Fs * _exp(-Ftau * v * v)) * s


def lugre(
    z: float,
    v: float,
    tau_s: float,
    B: float,
    Fc: float,
    Fs: float,
    g1: float,
    g2: float,
    sigma0: float,
    sigma1: float,
    vs: float,
    delta: float,
    h: float,
) -> tuple[float, float]:
    """LuGre over one sub-step ``h`` [s] at the held velocity ``v``: the friction torque [Nm] and the new ``z`` [rad].

    ``z`` relaxes exactly toward ``s(v) sgn(v) / sigma0`` at the rate ``sigma0 |v| / s(v)``, ``s(v) = Fc + Fs
    exp(-|v / vs|^delta)`` the unloaded Stribeck curve; the load scales the bristles' force by
    ``lam = g(v) / s(v)``: the torque is ``lam (sigma0 z_new + sigma1 exp(-(v / vs)^2) (z_new - z) / h) + B v``.
    """
    a = abs(tau_s)
    av = abs(v)
    # s(v), the unloaded Stribeck curve, and the load's factor on it: lam = (Fc g_L(tau_s) + Fs E) / (Fc + Fs E)
    E = Fs * _exp(-((av / vs) ** delta))
    s = Fc + E
    lam = (Fc * (1.0 + g1 * a + g2 * a * a) + E) / s
    if av > 0.0:
        z_ss = s / sigma0 if v > 0.0 else -s / sigma0
        # dz/dt = v - sigma0 |v| z / s(v), linear in z at a held v: exact over h
        z_new = z_ss + (z - z_ss) * _exp(-sigma0 * av / s * h)
    else:
        z_new = z
    # the micro-damping, in presliding only
    damping = sigma1 * _exp(-((v / vs) ** 2))
    return lam * (sigma0 * z_new + damping * (z_new - z) / h) + B * v, z_new


def lugre_steady_state(
    v: float, tau_s: float, B: float, Fc: float, Fs: float, g1: float, g2: float, vs: float, delta: float
) -> float:
    """LuGre's steady-state friction at a constant velocity: ``g(v) sgn(v) + B v`` [Nm] (the closed form of a test)."""
    a = abs(tau_s)
    g = Fc * (1.0 + g1 * a + g2 * a * a) + Fs * _exp(-((abs(v) / vs) ** delta))
    return (g if v > 0.0 else (-g if v < 0.0 else 0.0)) + B * v


def ripple(th: float, gear_ratio: float, a_wg: float, a_out: float, phase_wg: float, phase_out: float) -> float:
    """The drive's ripple torque at motor angle ``th`` [rad, joint side] [Nm, rotor side]."""
    return a_wg * _sin(2.0 * gear_ratio * th + phase_wg) + a_out * _sin(th + phase_out)


# ---------------------------------------------------------------- the same on arrays
def friction_eq4_array(v: F64, tau_s: F64, B: F64, Fc: F64, Fs: F64, Ftau: F64, g1: F64, g2: F64) -> F64:
    """:func:`friction_eq4` elementwise."""
    a = np.abs(tau_s)
    out: F64 = B * v + (Fc * (1.0 + g1 * a + g2 * a * a) + Fs * np.exp(-Ftau * v * v)) * np.sign(v)
    return out


def lugre_array(
    z: F64,
    v: F64,
    tau_s: F64,
    B: F64,
    Fc: F64,
    Fs: F64,
    g1: F64,
    g2: F64,
    sigma0: F64,
    sigma1: F64,
    vs: F64,
    delta: F64,
    h: float,
) -> tuple[F64, F64]:
    """:func:`lugre` elementwise."""
    a = np.abs(tau_s)
    av = np.abs(v)
    E = Fs * np.exp(-((av / vs) ** delta))
    s = Fc + E
    lam = (Fc * (1.0 + g1 * a + g2 * a * a) + E) / s
    z_ss = np.sign(v) * s / sigma0
    # at v = 0 the rate is 0 and z_ss 0: z_new = z, as the float form
    z_new = z_ss + (z - z_ss) * np.exp(-sigma0 * av / s * h)
    F: F64 = lam * (sigma0 * z_new + sigma1 * np.exp(-((v / vs) ** 2)) * (z_new - z) / h) + B * v
    return F, z_new


def ripple_array(th: F64, gear_ratio: F64, a_wg: F64, a_out: F64, phase_wg: F64, phase_out: F64) -> F64:
    """:func:`ripple` elementwise."""
    out: F64 = a_wg * np.sin(2.0 * gear_ratio * th + phase_wg) + a_out * np.sin(th + phase_out)
    return out


# ---------------------------------------------------------------- many runs' truths
class PlantTruth:
    """The truths of ``R`` runs of ``n`` modules: every :class:`JointTruth` field as an ``(R, n)`` array, and
    the per-sample parts of the truth (temperature, actuator, sensors, stamps).

    :meth:`at` sets the sample's temperature-dependent values (``B``, ``Fc``, ``Fs`` as ``B_t``, ``Fc_t``,
    ``Fs_t``; ``k_t`` the torque constant; ``offset_t`` the sensor's); the sub-step torques read them.
    """

    def __init__(self, joints: Sequence[Sequence[JointTruth]]) -> None:
        if not joints or not joints[0] or any(len(run) != len(joints[0]) for run in joints):
            raise ValueError("PlantTruth needs R runs of the same n >= 1 modules")
        self.R, self.n = len(joints), len(joints[0])
        self.joints = [list(run) for run in joints]
        for f in fields(JointTruth):
            setattr(self, f.name, np.array([[getattr(j, f.name) for j in run] for run in joints], dtype=np.float64))
        self.lugre_mask = self.lugre.astype(bool)
        self.any_lugre = bool(self.lugre_mask.any())
        self.all_lugre = bool(self.lugre_mask.all())
        self.thermal = bool(
            np.any(self.dT_start != 0.0) or np.any(self.dT_operating != 0.0) or np.any(self.drift != 0.0)
        )
        self.any_ripple = bool(np.any(self.ripple_wg != 0.0) or np.any(self.ripple_out != 0.0))
        self.encoder_mask = self.counts > 0
        self.any_encoder = bool(self.encoder_mask.any())
        # radians per count at the joint: 2 pi / (counts gamma)
        self.count_angle = np.where(self.encoder_mask, TWO_PI / np.maximum(self.counts, 1.0) / self.gear_ratio, 0.0)
        self.sensor_plain = bool(
            np.all(self.sensor_gain == 1.0)
            and np.all(self.sensor_offset == 0.0)
            and np.all(self.sensor_drift == 0.0)
            and (not self.thermal or np.all(self.c_sensor_offset == 0.0))
        )
        self.any_timing = bool(np.any(self.jitter > 0.0) or np.any(self.drop > 0.0))
        self.in_class = not (
            self.any_lugre
            or self.thermal
            or self.any_ripple
            or self.any_encoder
            or not self.sensor_plain
            or np.any(self.torque_constant != 1.0)
            or self.any_timing
        )
        self._counts_prev = np.zeros((self.R, self.n))
        self.at(0.0)

    # declared for the type checker: set from JointTruth's fields in __init__, each (R, n)
    B: F64
    Fc: F64
    Fs: F64
    Ftau: F64
    g1: F64
    g2: F64
    M: F64
    gear_ratio: F64
    lugre: F64
    sigma0: F64
    sigma1: F64
    vs: F64
    delta: F64
    dT_start: F64
    dT_operating: F64
    warm_up: F64
    drift: F64
    drift_w: F64
    drift_phase: F64
    c_viscous: F64
    c_coulomb: F64
    ripple_wg: F64
    ripple_out: F64
    phase_wg: F64
    phase_out: F64
    torque_constant: F64
    c_torque_constant: F64
    sensor_gain: F64
    sensor_offset: F64
    c_sensor_offset: F64
    sensor_drift: F64
    counts: F64
    jitter: F64
    drop: F64

    def temperature(self, t: float) -> F64:
        """Each module's ``dT(t)`` [K] from the temperature its robot-file friction holds at."""
        # dT = op + (start - op) exp(-t / tau) + A sin(w t + phi)
        out: F64 = (
            self.dT_operating
            + (self.dT_start - self.dT_operating) * np.exp(-t / self.warm_up)
            + self.drift * np.sin(self.drift_w * t + self.drift_phase)
        )
        return out

    def at(self, t: float) -> None:
        """The values of sample time ``t`` [s] that depend on the temperature (and the sensor's creep)."""
        self.t = t
        if self.thermal:
            dT = self.temperature(t)
            # the lubricant warms: B exp(-c_B dT), Fc and Fs exp(-c_C dT)
            fv, fc = np.exp(-self.c_viscous * dT), np.exp(-self.c_coulomb * dT)
            self.B_t, self.Fc_t, self.Fs_t = self.B * fv, self.Fc * fc, self.Fs * fc
            # k(T) = k (1 + c_k dT)
            self.k_t = self.torque_constant * (1.0 + self.c_torque_constant * dT)
            self.offset_t = self.sensor_offset + self.c_sensor_offset * dT + self.sensor_drift * t
        else:
            self.B_t, self.Fc_t, self.Fs_t = self.B, self.Fc, self.Fs
            self.k_t = self.torque_constant
            self.offset_t = self.sensor_offset + self.sensor_drift * t

    def rotor_torques(self, z: F64, th: F64, thd: F64, tau_s: F64, h: float) -> tuple[F64, F64]:
        """Friction plus ripple on each rotor over one sub-step [Nm], and LuGre's new ``z`` (unchanged where eq (4))."""
        if self.all_lugre:
            F, z = lugre_array(
                z, thd, tau_s, self.B_t, self.Fc_t, self.Fs_t, self.g1, self.g2, self.sigma0, self.sigma1,
                self.vs, self.delta, h,
            )  # fmt: skip
        else:
            F = friction_eq4_array(thd, tau_s, self.B_t, self.Fc_t, self.Fs_t, self.Ftau, self.g1, self.g2)
            if self.any_lugre:
                F_l, z_l = lugre_array(
                    z, thd, tau_s, self.B_t, self.Fc_t, self.Fs_t, self.g1, self.g2, self.sigma0, self.sigma1,
                    self.vs, self.delta, h,
                )  # fmt: skip
                F = np.where(self.lugre_mask, F_l, F)
                z = np.where(self.lugre_mask, z_l, z)
        if self.any_ripple:
            F = F + ripple_array(th, self.gear_ratio, self.ripple_wg, self.ripple_out, self.phase_wg, self.phase_out)
        return F, z

    def rotor_torques_of(self, run: int) -> _RunTorques:
        """The float form of :meth:`rotor_torques` for one run (what :class:`~sim_bus.chain.ChainPlant` steps)."""
        return _RunTorques(self, run)

    def initial_z(self, thd: F64, tau_s: F64) -> F64:
        """LuGre's bristles at the start: sliding at the start's velocity (0 where it stands still, or eq (4))."""
        s = self.Fc_t + self.Fs_t * np.exp(-((np.abs(thd) / self.vs) ** self.delta))
        out: F64 = np.where(self.lugre_mask, np.sign(thd) * s / self.sigma0, 0.0)
        return out

    def delivered(self, u: F64) -> F64:
        """What the actuators deliver for the torques ``u`` they are driven to [Nm]: ``k(T) u``."""
        out: F64 = self.k_t * u
        return out

    def start_encoders(self, th: F64, thd: F64, dt: float) -> None:
        """The encoders' previous counts, as if they had run before ``t = 0`` at the start's velocity."""
        self._counts_prev = np.floor((th - thd * dt) / np.where(self.encoder_mask, self.count_angle, 1.0))

    def measure(self, th: F64, thd: F64, tau_s: F64, v_noise: F64, t_noise: F64, dt: float) -> tuple[F64, F64, F64]:
        """What each module reads of its motor angle, velocity and torque sensor at this sample (before the
        scenario's quantization); the encoders' counts move on."""
        ts = tau_s + t_noise if self.sensor_plain else self.sensor_gain * tau_s + self.offset_t + t_noise
        if not self.any_encoder:
            return th, thd + v_noise, ts
        unit = np.where(self.encoder_mask, self.count_angle, 1.0)
        counts = np.floor(th / unit)
        q_enc = counts * unit
        qd_enc = (counts - self._counts_prev) * unit / dt
        self._counts_prev = counts
        q_m: F64 = np.where(self.encoder_mask, q_enc, th)
        qd_m: F64 = np.where(self.encoder_mask, qd_enc, thd + v_noise)
        return q_m, qd_m, ts

    def keep_state_of(self, previous: PlantTruth, keep: int) -> None:
        """The first ``keep`` modules' encoder counts carried over from ``previous`` (a chain extended or shortened)."""
        self._counts_prev[:, :keep] = previous._counts_prev[:, :keep]

    def timing(self, seeds: Sequence[int], T: int, dt: float) -> tuple[F64 | None, NDArray[np.bool_] | None]:
        """Each sample's stamp ``(T, R, n)`` [s] and whether it arrives, drawn per run from its own seed (a stream
        apart from the noise's); ``(None, None)`` when no module has jitter or losses."""
        if not self.any_timing:
            return None, None
        stamps = np.empty((T, self.R, self.n))
        kept = np.ones((T, self.R, self.n), dtype=bool)
        grid = np.arange(T, dtype=np.float64) * dt
        for r, seed in enumerate(seeds):
            rng = np.random.default_rng([seed, 0x7153])
            # each stamp off its instant by clipped Gaussian jitter: +-0.4 dt keeps them increasing
            err = np.clip(rng.standard_normal((T, self.n)) * self.jitter[r], -0.4 * dt, 0.4 * dt)
            stamps[:, r] = grid[:, None] + err
            kept[:, r] = rng.uniform(size=(T, self.n)) >= self.drop[r]
        return stamps, kept


class _RunTorques:
    """One run's :meth:`PlantTruth.rotor_torques` on Python floats, with the run's constants as lists."""

    def __init__(self, truth: PlantTruth, run: int) -> None:
        self.truth, self.run = truth, run
        row = {
            name: getattr(truth, name)[run].tolist() for name in ("Ftau", "g1", "g2", "sigma0", "sigma1", "vs", "delta")
        }
        self.Ftau, self.g1, self.g2 = row["Ftau"], row["g1"], row["g2"]
        self.sigma0, self.sigma1, self.vs, self.delta = row["sigma0"], row["sigma1"], row["vs"], row["delta"]
        self.lugre = truth.lugre_mask[run].tolist()
        self.ripple = truth.any_ripple
        self.gamma = truth.gear_ratio[run].tolist()
        self.rp = [truth.ripple_wg[run].tolist(), truth.ripple_out[run].tolist()]
        self.ph = [truth.phase_wg[run].tolist(), truth.phase_out[run].tolist()]
        self.refresh()

    def refresh(self) -> None:
        """Take the truth's current temperature-dependent values (after :meth:`PlantTruth.at`)."""
        r = self.run
        tr = self.truth
        self.B, self.Fc, self.Fs = tr.B_t[r].tolist(), tr.Fc_t[r].tolist(), tr.Fs_t[r].tolist()

    def __call__(self, z: list[float], th: list[float], thd: list[float], tau_s: list[float], h: float) -> list[float]:
        """Each rotor's friction plus ripple over one sub-step [Nm]; LuGre's ``z`` is advanced in place."""
        out = []
        for i in range(len(thd)):
            if self.lugre[i]:
                F, z[i] = lugre(
                    z[i], thd[i], tau_s[i], self.B[i], self.Fc[i], self.Fs[i], self.g1[i], self.g2[i],
                    self.sigma0[i], self.sigma1[i], self.vs[i], self.delta[i], h,
                )  # fmt: skip
            else:
                F = friction_eq4(
                    thd[i], tau_s[i], self.B[i], self.Fc[i], self.Fs[i], self.Ftau[i], self.g1[i], self.g2[i]
                )
            if self.ripple:
                F += ripple(th[i], self.gamma[i], self.rp[0][i], self.rp[1][i], self.ph[0][i], self.ph[1][i])
            out.append(F)
        return out
