"""Configuration models: a robot (its modules) and the detector settings.

Both are pydantic models with ``extra="forbid"`` and strict types, loaded from YAML.
A bad value fails with a :class:`~mrr_contract.errors.ConfigError` naming the file,
the field (a dotted path such as ``modules.1.rho_c``) and what is allowed.

A detector file holds ``defaults`` for every module and per-module overrides, since
``t_c`` and ``rho_c`` are calibrated per module (paper Section III, eq (53))::

    defaults: {alpha: 1.0, beta: 10.0, Gamma: [3.5, 2.0, 2.25, 3.0], ...}
    modules:
      1: {t_c: 12.0, rho_c: 0.004}
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import Field, PrivateAttr, ValidationError, field_validator, model_validator

from .errors import ConfigError
from .kinds import DetectorKind

__all__ = [
    "CalibrationRecord",
    "DetectorConfig",
    "DetectorSettings",
    "FrictionParams",
    "HoldoutRecord",
    "IDENTIFIED",
    "IdentificationRecord",
    "LinkConfig",
    "ModuleCalibrationRecord",
    "ModuleConfig",
    "RobotConfig",
    "TorqueSensorConfig",
    "ValidationRecord",
    "default_config_path",
    "detector_config_from_text",
    "dump_detector_config",
    "load_detector_config",
    "load_robot_config",
    "load_yaml",
    "parse_yaml",
    "validation_problems",
]

from ._fields import FiniteFloat, NonNegativeFloat, PositiveFloat, Vector3, Vector4, _Model
from .realism import RealismConfig
from .ros2_mapping import Ros2Mapping


class FrictionParams(_Model):
    """Friction parameters of eq (4)-(6); in a robot file, the module's identified (or, in simulation, true) values."""

    B: NonNegativeFloat = Field(description="viscous friction coefficient [Nm s/rad]")
    Fc: NonNegativeFloat = Field(description="Coulomb friction at zero payload [Nm]")
    Fs: NonNegativeFloat = Field(description="static friction parameter [Nm]")
    Ftau: NonNegativeFloat = Field(description="Stribeck parameter [s^2/rad^2]")
    g1: NonNegativeFloat = Field(description="payload dependence, eq (6) [1/Nm]")
    g2: NonNegativeFloat = Field(description="payload dependence, eq (6) [1/Nm^2]")

    @property
    def theta(self) -> tuple[float, float, float, float]:
        """``theta = (B, Fc, Fs, Ftau)`` of eq (10)."""
        return (self.B, self.Fc, self.Fs, self.Ftau)


IDENTIFIED = ("rotor_inertia", "B", "Fc", "Fs", "Ftau", "g1", "g2")


class ValidationRecord(_Model):
    """An identification on logs it was not fitted on: the filtered prediction error, in the detector's units."""

    samples: Annotated[int, Field(ge=0)]
    rms: NonNegativeFloat = Field(description="[Nm]")
    p99: NonNegativeFloat = Field(description="99th percentile of |e| [Nm]")
    p999: NonNegativeFloat = Field(description="99.9th percentile of |e| [Nm]")
    max_abs: NonNegativeFloat = Field(description="[Nm]")
    iat_ratio: NonNegativeFloat = Field(
        description="the residual's integrated autocorrelation time over that of filtered white noise (1: white)"
    )


class IdentificationRecord(_Model):
    """How a module's friction (and rotor inertia) were identified from its own data (written by ``mrr identify``).

    ``std_error`` is each parameter's standard error (0 where refused: the robot file's value was kept, with the
    reason in ``refused``); ``structural`` is eq (30)'s structural term for the ``bounded`` detector [Nm]: the
    99.9th percentile of the validation logs' filtered prediction error (the fit's own when none was kept out).
    """

    method: str
    created: str
    sources: list[str]
    validation_sources: list[str] = Field(default_factory=list)
    alpha: PositiveFloat = Field(description="the filter of eq (19) the residuals are in [1/s]")
    beta: PositiveFloat = Field(description="[1/s]")
    std_error: dict[str, NonNegativeFloat] = Field(description="per parameter (rotor_inertia, B, Fc, Fs, Ftau, g1, g2)")
    refused: dict[str, str] = Field(default_factory=dict, description="parameter -> why the log could not tell it")
    previous: dict[str, FiniteFloat] = Field(default_factory=dict, description="the robot file's values before")
    samples: Annotated[int, Field(ge=0)]
    effective_samples: NonNegativeFloat
    residual_rms: NonNegativeFloat = Field(description="the fit's filtered residual [Nm]")
    iat_ratio: NonNegativeFloat
    validation: ValidationRecord | None = None
    structural: NonNegativeFloat = Field(description="eq (30)'s structural term [Nm]")

    @field_validator("std_error", "refused", "previous")
    @classmethod
    def _known_parameters(cls, v: dict[str, Any]) -> dict[str, Any]:
        unknown = sorted(set(v) - set(IDENTIFIED))
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown}; the identified ones are {list(IDENTIFIED)}")
        return v


class LinkConfig(_Model):
    """The link a module drives, for the simulated plant (frame: at the module's joint, axes as the parent's
    at q = 0)."""

    mass: PositiveFloat = Field(description="[kg]")
    com: Vector3 = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="centre of mass in the link frame [m]")
    inertia: Annotated[list[PositiveFloat], Field(min_length=3, max_length=3)] = Field(
        description="principal moments about the centre of mass, along the link frame's axes [kg m^2]"
    )
    child_offset: Vector3 = Field(
        default_factory=lambda: [0.0, 0.0, 0.0],
        description="where the next module's joint sits, in this link's frame [m]",
    )


class TorqueSensorConfig(_Model):
    """The joint torque sensor as a stiff elastic element between the speed reducer and the link."""

    stiffness: PositiveFloat = Field(default=2000.0, description="[Nm/rad], link side")
    damping: NonNegativeFloat = Field(default=2.0, description="[Nm s/rad], link side")


class ModuleConfig(_Model):
    """One joint module: rotor, speed reducer, joint torque sensor (paper Fig. 1)."""

    id: Annotated[int, Field(ge=1, description="module id, 1 = base; also its chain position order")]
    name: str | None = Field(default=None, description="free label")
    rotor_inertia: PositiveFloat = Field(description="I_m, rotor inertia about its axis [kg m^2]")
    gear_ratio: PositiveFloat = Field(description="gamma, reduction ratio [-]")
    friction: FrictionParams
    joint_axis: Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)] = Field(
        default_factory=lambda: [0.0, 0.0, 1.0], description="joint axis z_i in the parent frame [-]"
    )
    link: LinkConfig | None = Field(default=None, description="the driven link, needed by the simulated plant")
    torque_sensor: TorqueSensorConfig = Field(default_factory=TorqueSensorConfig)
    torque_limit: PositiveFloat | None = Field(
        default=None, description="the most the actuator delivers, either way [Nm, rotor side]; none: no limit"
    )
    joint_range: Annotated[list[FiniteFloat], Field(min_length=2, max_length=2)] | None = Field(
        default=None, description="the joint's travel [rad], lower then upper (motions drawn for a study keep in it)"
    )
    identification: IdentificationRecord | None = Field(
        default=None, description="how friction and rotor_inertia were identified (mrr identify), with standard errors"
    )

    @field_validator("joint_range")
    @classmethod
    def _range_ordered(cls, v: list[float] | None) -> list[float] | None:
        if v is not None and not v[0] < v[1]:
            raise ValueError("joint_range must be [lower, upper] with lower < upper")
        return v

    @field_validator("joint_axis")
    @classmethod
    def _axis_nonzero(cls, v: list[float]) -> list[float]:
        if math.hypot(*v) < 1e-9:
            raise ValueError("joint_axis must be a non-zero 3-vector")
        return v

    @property
    def unit_axis(self) -> tuple[float, float, float]:
        """``joint_axis`` normalized to unit length."""
        n = math.hypot(*self.joint_axis)
        x, y, z = (c / n for c in self.joint_axis)
        return (x, y, z)


class RobotConfig(_Model):
    """A modular robot: its name and its modules, base first."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]+$", description="robot name, used in Zenoh keys")]
    modules: Annotated[list[ModuleConfig], Field(min_length=1)]
    gravity: Vector3 = Field(default_factory=lambda: [0.0, 0.0, -9.81], description="in the base frame [m/s^2]")
    _source: str = PrivateAttr(default="robot configuration")
    urdf: str | None = Field(
        default=None,
        description="URDF for the link side instead of the modules' link entries (relative to the robot file); "
        "its revolute joints, in order, are the modules",
    )
    realism: RealismConfig | None = Field(
        default=None,
        description="the simulated plant's own truth models for every module (mrr_contract.realism); a scenario's "
        "plant.realism and its modules' override them",
    )
    ros2: Ros2Mapping | None = Field(
        default=None,
        description="a ROS 2 robot's topics, joints and sides (mrr_contract.ros2_mapping): what mrr ros2-bridge and "
        "a rosbag2 log are read by",
    )

    @property
    def source(self) -> str:
        """The file this robot was loaded from (for error messages)."""
        return self._source

    @model_validator(mode="after")
    def _unique_ids(self) -> RobotConfig:
        ids = [m.id for m in self.modules]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"module ids must be unique; repeated: {dup}")
        if self.ros2 is not None:
            unknown = sorted(set(self.ros2.joints) - set(ids))
            if unknown:
                raise ValueError(f"ros2.joints names module(s) {unknown}, which the robot does not have ({ids})")
        return self

    def module(self, module_id: int) -> ModuleConfig:
        """The module with this id."""
        for m in self.modules:
            if m.id == module_id:
                return m
        raise KeyError(f"robot {self.name!r} has no module {module_id} (modules: {[m.id for m in self.modules]})")


class DetectorSettings(_Model):
    """One module's detector settings (Section III; paper values of Section IV as defaults)."""

    detector: DetectorKind = Field(
        default="adaptive",
        description="adaptive (the paper's), fixed_model (Gamma = 0), bounded (eq (30)-(31)), acceleration "
        "(eq (17)), momentum (the chain's generalized momentum observer: offline only)",
    )
    alpha: PositiveFloat = Field(default=1.0, description="filter gain of eq (19) [1/s]")
    beta: PositiveFloat = Field(default=10.0, description="filter pole of eq (19) [1/s]")
    Gamma: list[FiniteFloat] | list[list[FiniteFloat]] = Field(
        default_factory=lambda: [3.5, 2.0, 2.25, 3.0],
        description="adaptive gain of eq (33): 4 diagonal entries or a symmetric positive definite 4x4",
    )
    sigma0: PositiveFloat = Field(default=0.1, description="sigma-modification gain of eq (34)")
    M0: PositiveFloat = Field(default=150.0, description="sigma-modification bound of eq (34), above |theta|")
    epsilon: PositiveFloat = Field(default=1e-3, description="dead-zone offset of eq (53) before t_c [Nm]")
    threshold: Literal["dead_zone", "fixed"] = Field(
        default="dead_zone", description="eq (53) dead zone, or eq (31) fixed threshold rho_c"
    )
    t_c: NonNegativeFloat | None = Field(default=None, description="convergence time of eq (53) [s]")
    rho_c: PositiveFloat | None = Field(default=None, description="threshold after t_c (eq 53) or fixed (eq 31) [Nm]")
    theta_hat0: Vector4 | None = Field(default=None, description="initial estimate (B, Fc, Fs, Ftau)")
    theta_hat0_scale: Vector4 | None = Field(
        default=None, description="initial estimate as factors of the robot file's friction (B, Fc, Fs, Ftau)"
    )
    max_abs_input: PositiveFloat = Field(default=1e6, description="samples beyond this magnitude are rejected")
    uncertainty: NonNegativeFloat = Field(
        default=0.3,
        description="bounded: each friction parameter within this fraction of theta_hat(0), for eq (30)'s bound",
    )
    uncertainty_sigmas: PositiveFloat | None = Field(
        default=None,
        description="bounded: each parameter within this many standard errors of the robot file's identification "
        "(its modules' identification block), plus its structural term, instead of the flat uncertainty",
    )
    derivative_cutoff: PositiveFloat = Field(
        default=100.0, description="acceleration: the cutoff of the velocity's differentiation [rad/s]"
    )
    observer_gain: PositiveFloat = Field(default=10.0, description="momentum: the observer's gain K_O [1/s]")

    @field_validator("Gamma")
    @classmethod
    def _gamma_pd(cls, v: list[Any]) -> list[Any]:
        if all(isinstance(x, float | int) for x in v):
            if len(v) != 4 or not all(x > 0 for x in v):
                raise ValueError("Gamma as a list must be 4 positive diagonal entries")
            return v
        if len(v) != 4 or not all(isinstance(r, list) and len(r) == 4 for r in v):
            raise ValueError("Gamma as a matrix must be 4x4")
        if any(abs(v[i][j] - v[j][i]) > 1e-12 for i in range(4) for j in range(4)):
            raise ValueError("Gamma must be symmetric")
        if not _is_positive_definite(v):
            raise ValueError("Gamma must be positive definite")
        return v

    @model_validator(mode="after")
    def _one_initial_estimate(self) -> DetectorSettings:
        if self.theta_hat0 is not None and self.theta_hat0_scale is not None:
            raise ValueError("give theta_hat0 or theta_hat0_scale, not both")
        return self

    def gamma_matrix(self) -> tuple[tuple[float, ...], ...]:
        """``Gamma`` as a 4x4 tuple of rows."""
        g = self.Gamma
        if all(isinstance(x, float | int) for x in g):
            return tuple(tuple(float(g[i]) if i == j else 0.0 for j in range(4)) for i in range(4))  # type: ignore[arg-type]
        return tuple(tuple(float(x) for x in row) for row in g)  # type: ignore[union-attr]

    def initial_estimate(self, module: ModuleConfig) -> tuple[float, float, float, float]:
        """``theta_hat(0)`` for this module: absolute, or scaled from the robot file's friction."""
        if self.theta_hat0 is not None:
            b, c, s, t = self.theta_hat0
            return (b, c, s, t)
        scale = self.theta_hat0_scale or [1.0, 1.0, 1.0, 1.0]
        b, c, s, t = (x * k for x, k in zip(module.friction.theta, scale, strict=True))
        return (b, c, s, t)


class ModuleCalibrationRecord(_Model):
    """How one module's ``t_c`` and ``rho_c`` were found (written by ``mrr calibrate``)."""

    t_settle: NonNegativeFloat = Field(description="latest settling time over the runs [s]")
    e_steady: NonNegativeFloat = Field(description="largest steady-state |e| over the runs [Nm]")
    e_after_tc: NonNegativeFloat = Field(description="largest |e| after t_c over the runs [Nm]")
    e_max: NonNegativeFloat = Field(description="largest |e| over the runs, transient included [Nm]")
    runs: Annotated[int, Field(ge=1)]
    duration: NonNegativeFloat = Field(description="shortest run [s]")
    gumbel: list[float] | None = Field(
        default=None, description="with a tail model: the Gumbel law's mu and scale fitted to the 1-s maxima [Nm]"
    )
    blocks: Annotated[int, Field(ge=1)] | None = Field(default=None, description="1-s maxima it was fitted to")


class HoldoutRecord(_Model):
    """How one module's calibrated detector did on fault-free logs the calibration did not see."""

    runs: Annotated[int, Field(ge=0)] = Field(description="held-out logs with this module")
    false_alarms: Annotated[int, Field(ge=0)] = Field(description="flags raised over them")
    margin_used: NonNegativeFloat = Field(
        description="the largest (|e| - b) / rho_c after t_c over them: 1 is at the threshold"
    )


class CalibrationRecord(_Model):
    """Provenance of the calibrated ``t_c`` / ``rho_c`` values in a detector file."""

    method: str
    margin: Annotated[float, Field(gt=1.0)] = Field(description="rho_c = margin * e_after_tc")
    time_margin: Annotated[float, Field(ge=1.0)] = Field(description="t_c = time_margin * t_settle")
    steady_fraction: Annotated[float, Field(gt=0.0, lt=1.0)]
    settle_factor: Annotated[float, Field(ge=1.0)]
    tail_hours: Annotated[float, Field(gt=0.0)] | None = Field(
        default=None, description="rho_c from a tail model for this return period [h] (none: margin on the maximum)"
    )
    sources: list[str]
    created: str
    modules: dict[int, ModuleCalibrationRecord]
    holdout_sources: list[str] = Field(default_factory=list, description="the fault-free logs kept out")
    holdout: dict[int, HoldoutRecord] = Field(default_factory=dict, description="per module, on them")


class DetectorConfig(_Model):
    """A detector file: defaults for every module, per-module overrides, calibration provenance."""

    defaults: DetectorSettings = Field(default_factory=DetectorSettings)
    modules: dict[Annotated[int, Field(ge=1)], dict[str, Any]] = Field(default_factory=dict)
    calibration: CalibrationRecord | None = None

    @model_validator(mode="after")
    def _overrides_valid(self) -> DetectorConfig:
        problems: list[tuple[str, str]] = []
        for module_id in self.modules:
            try:
                self.settings_for(module_id)
            except ValidationError as exc:
                problems += _problems(exc, prefix=("modules", module_id), known=self.modules[module_id])
        if problems:
            raise _NestedProblemsError(problems)
        return self

    def settings_for(self, module_id: int) -> DetectorSettings:
        """The defaults with this module's overrides applied."""
        override = self.modules.get(module_id, {})
        if not override:
            return self.defaults
        merged = {**self.defaults.model_dump(exclude_unset=True), **override}
        if "theta_hat0" in override:
            merged.pop("theta_hat0_scale", None)
        if "theta_hat0_scale" in override:
            merged.pop("theta_hat0", None)
        return DetectorSettings.model_validate(merged)


class _NestedProblemsError(ValueError):
    """Carries already-located problems out of a model validator."""

    def __init__(self, problems: list[tuple[str, str]]) -> None:
        self.problems = problems
        super().__init__("; ".join(f"{f}: {m}" for f, m in problems))


def _is_positive_definite(m: list[list[float]]) -> bool:
    # Cholesky in plain Python: no numpy needed for a 4x4 check
    n = len(m)
    L = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = m[i][j] - sum(L[i][k] * L[j][k] for k in range(j))
            if i == j:
                if s <= 0.0:
                    return False
                L[i][i] = math.sqrt(s)
            else:
                L[i][j] = s / L[j][j]
    return True


def _problems(
    exc: ValidationError, prefix: tuple[Any, ...] = (), known: Mapping[str, Any] | None = None
) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for err in exc.errors(include_url=False):
        loc = tuple(err["loc"])
        if known is not None and loc and loc[0] not in known:
            # the merged value came from the defaults section
            loc = ("defaults", *loc)
            full = loc
        else:
            full = prefix + loc
        field = ".".join(str(p) for p in full)
        msg = err["msg"].removeprefix("Value error, ")
        ctx_error = err.get("ctx", {}).get("error")
        if isinstance(ctx_error, _NestedProblemsError):
            out += ctx_error.problems
            continue
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        got = err.get("input")
        if err["type"] not in ("missing",) and not isinstance(got, dict | list):
            msg += f" (got {got!r})"
        out.append((field, msg))
    return out


def validation_problems(exc: ValidationError) -> list[tuple[str, str]]:
    """Each error of ``exc`` as (dotted field, what is wrong), as a :class:`ConfigError` lists them."""
    return _problems(exc)


class _Loader(yaml.SafeLoader):
    """YAML 1.1 safe loader that also reads ``1e-3`` (no dot) as a float, as YAML 1.2 does."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def load_yaml(path: str | Path) -> Any:
    """Parse a YAML file, raising :class:`ConfigError` with the line on a syntax error."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ConfigError(str(p), [("", f"cannot read: {exc.strerror or exc}")]) from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(str(p), [("", f"not UTF-8 text (byte {exc.start})")]) from exc
    return parse_yaml(text, str(p))


def parse_yaml(text: str, source: str) -> Any:
    """Parse YAML text, raising :class:`ConfigError` naming ``source`` and the line on a syntax error."""
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        raise ConfigError(source, [("", f"not valid YAML: {where}{getattr(exc, 'problem', exc)}")]) from exc


def _validate(model: type[_Model], data: Any, source: str) -> Any:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(source, [("", f"expected a mapping at the top level, got {type(data).__name__}")])
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(source, _problems(exc)) from exc
    except _NestedProblemsError as exc:
        raise ConfigError(source, exc.problems) from exc


def load_robot_config(path: str | Path | None = None) -> RobotConfig:
    """Load a robot file (default: the paper's two-link robot, Table I)."""
    p = Path(path) if path is not None else default_config_path("robots/paper_two_link.yaml")
    robot: RobotConfig = _validate(RobotConfig, load_yaml(p), str(p))
    if robot.urdf is not None and not Path(robot.urdf).is_absolute():
        robot = robot.model_copy(update={"urdf": str((p.parent / robot.urdf).resolve())})
    robot._source = str(p)
    return robot


def load_detector_config(path: str | Path | None = None, robot: RobotConfig | None = None) -> DetectorConfig:
    """Load a detector file (default: ``detectors/paper_two_link.yaml``, the evaluation study's best on held-out runs).

    The paper's Section IV settings, calibrated the same way, are ``detectors/paper.yaml``
    (docs/evaluation.md says why the default differs).

    With ``robot``, also check what depends on it: every module has ``rho_c`` (and
    ``t_c`` for the dead zone), and ``M0`` is above ``|theta|`` of the robot file's
    friction, as eq (34) requires.
    """
    p = Path(path) if path is not None else default_config_path("detectors/paper_two_link.yaml")
    cfg: DetectorConfig = _validate(DetectorConfig, load_yaml(p), str(p))
    if robot is not None:
        check_detector_for_robot(cfg, robot, str(p))
    return cfg


def detector_config_from_text(text: str, source: str, robot: RobotConfig | None = None) -> DetectorConfig:
    """Validate a detector file's text (as :func:`load_detector_config` does a file)."""
    cfg: DetectorConfig = _validate(DetectorConfig, parse_yaml(text, source), source)
    if robot is not None:
        check_detector_for_robot(cfg, robot, source)
    return cfg


def check_detector_for_robot(
    cfg: DetectorConfig, robot: RobotConfig, source: str, modules: Sequence[int] | None = None
) -> None:
    """Raise :class:`ConfigError` if ``cfg`` cannot serve every module of ``robot`` (or those of ``modules``)."""
    problems: list[tuple[str, str]] = []
    for m in robot.modules:
        if modules is not None and m.id not in modules:
            continue
        s = cfg.settings_for(m.id)
        where = f"modules.{m.id}" if m.id in cfg.modules else "defaults"
        if s.rho_c is None:
            problems.append((f"modules.{m.id}.rho_c", "missing: set it or run `mrr calibrate` on a fault-free log"))
        if s.threshold == "dead_zone" and s.t_c is None:
            problems.append((f"modules.{m.id}.t_c", "missing for the dead zone: set it or run `mrr calibrate`"))
        # eq (34) asks M0 > |theta| of an adapting detector; the robot file's friction is the best knowledge of theta
        norm = math.sqrt(sum(x * x for x in m.friction.theta))
        if s.detector == "adaptive" and not norm < s.M0:
            problems.append(
                (
                    f"{where}.M0",
                    f"must be above |theta| = {norm:.6g} of the robot file's friction (eq 34), got {s.M0!r}",
                )
            )
    if problems:
        raise ConfigError(source, problems)


def default_config_path(name: str) -> Path:
    """Path of a shipped config (``configs/`` in a checkout, package data when installed)."""
    checkout = Path(__file__).resolve().parent.parent / "configs" / name
    if checkout.exists():
        return checkout
    return Path(str(resources.files("mrr_contract").joinpath("_configs", name)))


def dump_detector_config(cfg: DetectorConfig, header: str = "") -> str:
    """YAML text of a detector config, with ``header`` as leading comment lines."""
    data = cfg.model_dump(exclude_none=True, exclude_unset=False)
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
    comments = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return comments + text
