"""Detectors built from the configuration: a robot file's module and its detector settings.

The one place that turns the validated configuration (:mod:`mrr_contract.config`) into the
core's plain records and a ready :class:`~module_agent.core.Detector`; the agent, ``mrr detect``
and ``mrr calibrate`` all build theirs here.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from mrr_contract.config import DetectorConfig, DetectorSettings, ModuleConfig, RobotConfig
from mrr_contract.errors import ConfigError

from .core import AccelerationDetector, Detector, DetectorParams, FaultDetector, ModuleModel

__all__ = [
    "DetectorMaker",
    "PER_MODULE",
    "build_detector",
    "detector_class",
    "detector_maker",
    "detector_params",
    "identified_bound",
    "module_model",
]

# the detector kinds a module runs on its own measurements (the momentum observer needs the whole chain)
PER_MODULE = ("adaptive", "fixed_model", "bounded", "acceleration")

# a picklable zero-argument maker of a fresh detector (what a worker process of `mrr detect` receives)
DetectorMaker = Callable[[], Detector]


def detector_class(settings: DetectorSettings) -> Callable[[ModuleModel, DetectorParams], Detector]:
    """The per-module class that runs ``settings.detector``: eq (17)'s on differentiated velocity, else the
    filtered scheme of eq (18)-(33), whose parameters (adaptation, eq (30)'s bound) make the other kinds."""
    return AccelerationDetector if settings.detector == "acceleration" else FaultDetector


def module_model(module: ModuleConfig) -> ModuleModel:
    """What a module's detector knows of its actuator, from its robot-file entry."""
    f = module.friction
    return ModuleModel(rotor_inertia=module.rotor_inertia, gear_ratio=module.gear_ratio, g1=f.g1, g2=f.g2)


def detector_params(settings: DetectorSettings, module: ModuleConfig, **overrides: object) -> DetectorParams:
    """Core parameters for one module; ``t_c`` and ``rho_c`` must be set (or overridden).

    Raises:
        ConfigError: ``t_c`` or ``rho_c`` missing, or a value the core refuses, naming the module.
    """
    values: dict[str, object] = {
        "theta_hat0": settings.initial_estimate(module),
        "alpha": settings.alpha,
        "beta": settings.beta,
        "Gamma": settings.gamma_matrix(),
        "sigma0": settings.sigma0,
        "M0": settings.M0,
        "epsilon": settings.epsilon,
        "t_c": settings.t_c,
        "rho_c": settings.rho_c,
        "threshold": settings.threshold,
        "max_abs_input": settings.max_abs_input,
        # the baselines: no adaptation but for the paper's scheme; eq (30)'s bound for "bounded"
        "adaptation": settings.detector == "adaptive",
        "uncertainty": settings.uncertainty if settings.detector == "bounded" else 0.0,
        "derivative_cutoff": settings.derivative_cutoff,
    }
    if settings.detector == "bounded" and settings.uncertainty_sigmas is not None:
        values |= identified_bound(settings, module)
    values.update(overrides)
    if values["rho_c"] is None or (values["t_c"] is None and values["threshold"] == "dead_zone"):
        raise ConfigError("detector settings", [(f"modules.{module.id}", "t_c and rho_c must be set")])
    if values["t_c"] is None:
        values["t_c"] = 0.0
    try:
        return DetectorParams(**values)  # type: ignore[arg-type]
    except ValueError as exc:
        raise ConfigError("detector settings", [(f"modules.{module.id}", str(exc))]) from None


def identified_bound(settings: DetectorSettings, module: ModuleConfig) -> dict[str, object]:
    """Eq (30)'s bound from the module's identification: ``k`` standard errors per parameter (``k`` =
    ``uncertainty_sigmas``; a refused parameter keeps the flat ``uncertainty`` on its value) and the structural term.

    Raises:
        ConfigError: the robot file's module has no identification.
    """
    rec = module.identification
    if rec is None:
        raise ConfigError(
            "detector settings",
            [
                (
                    f"modules.{module.id}.uncertainty_sigmas",
                    "needs the robot file's identification of this module (mrr identify writes it); "
                    "or give a flat uncertainty instead",
                )
            ],
        )
    k = settings.uncertainty_sigmas
    assert k is not None
    theta0 = settings.initial_estimate(module)
    half = tuple(
        k * rec.std_error[name] if name in rec.std_error and name not in rec.refused else settings.uncertainty * abs(v)
        for name, v in zip(("B", "Fc", "Fs", "Ftau"), theta0, strict=True)
    )
    return {"uncertainty_abs": half, "bound_offset": rec.structural, "uncertainty": 0.0}


def detector_maker(robot: RobotConfig, config: DetectorConfig, module_id: int) -> DetectorMaker:
    """A maker of fresh detectors for one module of ``robot`` (picklable, for worker processes).

    Raises:
        ConfigError: the settings choose a detector that needs more than one module's samples (momentum).
    """
    module = robot.module(module_id)
    settings = config.settings_for(module_id)
    if settings.detector not in PER_MODULE:
        raise ConfigError(
            "detector settings",
            [
                (
                    f"modules.{module_id}.detector",
                    f"{settings.detector!r} needs every module's samples at once: it runs offline only "
                    f"(mrr detect over a log); an agent runs one of {', '.join(PER_MODULE)}",
                )
            ],
        )
    params = detector_params(settings, module)
    return functools.partial(detector_class(settings), module_model(module), params)


def build_detector(robot: RobotConfig, config: DetectorConfig, module_id: int) -> Detector:
    """A ready detector for one module of ``robot``."""
    return detector_maker(robot, config, module_id)()
