"""Seeded synthetic single-module motions for the detector tests."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from module_agent.core import DetectorParams, ModuleModel
from mrr_contract.friction import friction_torque

# Table I, joint 1
THETA_1 = (0.12, 0.015, 0.0152, 100.0)
MODEL_1 = ModuleModel(rotor_inertia=1.68e-5, gear_ratio=101.0, g1=4.9, g2=0.6)


@dataclass(frozen=True)
class Motion:
    """A single module's samples: exact motor-side model eq (12) with delta = 0 unless added."""

    t: np.ndarray
    qd: np.ndarray
    tau_s: np.ndarray
    tau_cmd: np.ndarray

    def lists(self) -> tuple[list[float], list[float], list[float], list[float]]:
        return self.t.tolist(), self.qd.tolist(), self.tau_s.tolist(), self.tau_cmd.tolist()


def single_module_motion(
    duration: float,
    h: float,
    theta: tuple[float, float, float, float] = THETA_1,
    model: ModuleModel = MODEL_1,
    amplitudes: tuple[float, ...] = (0.8, 0.3),
    frequencies: tuple[float, ...] = (0.5, 1.7),
    jitter: float = 0.0,
    seed: int = 0,
    extra_torque=None,
) -> Motion:
    """Samples of ``tau = M qdd + F(qd, tau_s) + tau_s/gamma (+ extra)`` along a sum of sines.

    ``jitter`` in [0, 1) perturbs each sample instant by up to ``jitter * h / 2``, so the
    intervals are uneven; ``extra_torque(t)`` adds a term to the command (a fault
    ``zeta`` or a coupling ``delta``).
    """
    rng = np.random.default_rng(seed)
    n = round(duration / h) + 1
    t = np.arange(n) * h
    if jitter:
        t[1:-1] += rng.uniform(-0.5, 0.5, n - 2) * jitter * h
    phases = rng.uniform(0, 2 * np.pi, len(amplitudes))
    qd = np.zeros(n)
    qdd = np.zeros(n)
    for a, w, p in zip(amplitudes, frequencies, phases, strict=True):
        qd += a * w * np.cos(w * t + p)
        qdd -= a * w * w * np.sin(w * t + p)
    tau_s = 0.8 * np.sin(0.9 * t + 0.3) + 0.3 * np.cos(2.1 * t)
    tau = model.M * qdd + friction_torque(qd, tau_s, theta, model.g1, model.g2) + tau_s / model.gear_ratio
    if extra_torque is not None:
        tau = tau + extra_torque(t)
    return Motion(t, qd, tau_s, tau)


def paper_params(**kw: Any) -> DetectorParams:
    """The paper's Section IV settings around joint 1's true parameters."""
    values: dict[str, Any] = {"theta_hat0": THETA_1, "t_c": 1.0, "rho_c": 1e-3}
    values.update(kw)
    return DetectorParams(**values)


def steady_sample(k: int, module: int = 1, qd: float = 0.3, tau_s: float = 0.1, dt: float = 1e-3) -> dict[str, Any]:
    """Sample ``k`` of a module of the paper's robot turning at a constant ``qd`` [rad/s] under ``tau_s`` [Nm].

    ``tau_cmd`` is what the robot file's actuator needs for it (eq (1) at zero acceleration: the friction of
    eq (4) plus ``tau_s / gamma``), so a detector at the robot file's friction sees ``e = 0``: a good sample
    for the tests that care about transport, not about faults.
    """
    return {"t": k * dt, "seq": k, "q": 0.0, "qd": qd, "tau_cmd": _steady_command(module, qd, tau_s), "tau_s": tau_s}


@functools.lru_cache(maxsize=64)
def _steady_command(module: int, qd: float, tau_s: float) -> float:
    # the robot file is read once per (module, qd, tau_s), not once per sample of a test's loop
    from mrr_contract.config import load_robot_config
    from mrr_contract.friction import friction

    m = load_robot_config().module(module)
    f = m.friction
    return friction(qd, tau_s, f.theta, f.g1, f.g2) + tau_s / m.gear_ratio
