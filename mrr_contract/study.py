"""The evaluation study's configuration: what ``mrr evaluate`` draws and which detectors it compares.

``configs/studies/default.yaml`` is the shipped study. Pydantic models with ``extra="forbid"``, loaded
from YAML with the same error messages as the robot and detector files (file, field, what is allowed).

Sizes of faults are relative to each module's reference torque ``tau_ref``: the 95th percentile of
its ``|tau_cmd|`` over the study's calibration runs (rotor side [Nm]), so that one list of sizes fits a
small two-link arm and a 7-joint arm alike. The draw itself (every run's motion, payload, model error,
noise and fault) is written out with the results.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, field_validator, model_validator

from ._fields import FiniteFloat, NonNegativeFloat, PositiveFloat, Vector3, _Model
from .config import _validate, default_config_path, load_yaml
from .kinds import FaultKind
from .realism import RealismConfig

__all__ = [
    "CandidateConfig",
    "CommissioningDraw",
    "FaultDraw",
    "MismatchDraw",
    "MotionDraw",
    "NoiseDraw",
    "POOLED_CONDITION",
    "PayloadDraw",
    "QUICK_SHARE",
    "RealismDraw",
    "RobotDraw",
    "StudyConfig",
    "load_study_config",
    "realism_bounds",
]

# the matched-rate figures' name for a robot's conditions together (experiments.matched): no condition takes it
POOLED_CONDITION = "all conditions"

Fraction = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
Spread = Annotated[float, Field(ge=0.0, lt=1.0, allow_inf_nan=False)]


class _Range(_Model):
    """A closed interval ``[low, high]`` drawn uniformly."""

    low: NonNegativeFloat
    high: NonNegativeFloat

    @model_validator(mode="after")
    def _ordered(self) -> _Range:
        if self.high < self.low:
            raise ValueError(f"high {self.high} is below low {self.low}")
        return self


class MotionDraw(_Model):
    """Each module's desired motion: a sum of sines within its joint range and speed limits."""

    components: Annotated[int, Field(ge=1, le=8)] = Field(default=3, description="sines per module")
    frequency: _Range = Field(
        default_factory=lambda: _Range(low=0.5, high=6.0), description="[rad/s], drawn log-uniformly"
    )
    max_velocity: PositiveFloat = Field(default=2.0, description="bound on |qd_d| [rad/s]")
    max_acceleration: PositiveFloat = Field(default=15.0, description="bound on |qdd_d| [rad/s^2]")
    range_fraction: Annotated[float, Field(gt=0.0, le=1.0)] = Field(
        default=0.8, description="share of the joint range the motion may use"
    )
    default_range: PositiveFloat = Field(default=1.5, description="half-range of a joint without joint_range [rad]")


class PayloadDraw(_Model):
    """A point mass picked up at the tip of one module's link, perhaps released later."""

    probability: Fraction = Field(default=0.6, description="share of runs that carry one")
    mass: _Range = Field(description="[kg]")
    modules: list[Annotated[int, Field(ge=1)]] = Field(min_length=1, description="which link may carry it")
    com: Vector3 = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="in the link's frame [m]")
    release: Fraction = Field(default=0.5, description="share of payloads released before the run ends")


class MismatchDraw(_Model):
    """How far the plant's truth may be from the robot file: each factor uniform in ``1 +- spread``.

    The Coulomb part ``Fc g(tau_s)`` grows with the load: where ``Fc dg/dtau_s`` exceeds ``1 / gamma`` (Table
    I's actuators: 7 times), the drive locks itself while it brakes its load unless the controller cancels
    that term, and an error in ``Fc``, ``g1``, ``g2`` beyond about ``1 / (gamma Fc dg/dtau_s)`` makes the
    closed loop run away; keep ``coulomb`` and ``load`` below that for such actuators.
    """

    rotor_inertia: Spread = 0.1
    viscous: Spread = Field(default=0.2, description="B")
    coulomb: Spread = Field(default=0.2, description="Fc")
    stribeck: Spread = Field(default=0.2, description="Fs and Ftau, each its own factor")
    load: Spread = Field(default=0.2, description="g1, g2 of eq (6), each its own factor")
    link_mass: Spread = 0.1


class NoiseDraw(_Model):
    """Sensor noise standard deviations, uniform in their ranges."""

    velocity: _Range = Field(default_factory=lambda: _Range(low=0.5e-3, high=2e-3), description="[rad/s]")
    torque: _Range = Field(default_factory=lambda: _Range(low=0.5e-3, high=2e-3), description="[Nm]")


RealismDraw = dict[str, dict[str, Any]]


def realism_bounds(spec: RealismDraw) -> tuple[RealismConfig, RealismConfig]:
    """The two truths a realism draw reaches at its ranges' ends (every ``{low, high}`` at low, then at high).

    Raises:
        ValueError: a section, field or value the truth models do not take, or a range whose ends are not numbers.
    """
    ends = []
    for end in ("low", "high"):
        sections: dict[str, dict[str, Any]] = {}
        for name, fields in spec.items():
            if not isinstance(fields, dict):
                raise ValueError(f"realism.{name}: expected a mapping of its fields, got {fields!r}")
            values = {}
            for field, v in fields.items():
                if isinstance(v, dict):
                    if set(v) != {"low", "high"} or not all(isinstance(x, int | float) for x in v.values()):
                        raise ValueError(f"realism.{name}.{field}: a range is {{low: number, high: number}}, got {v!r}")
                    if v["high"] < v["low"]:
                        raise ValueError(f"realism.{name}.{field}: high {v['high']} is below low {v['low']}")
                values[field] = v[end] if isinstance(v, dict) else v
            sections[name] = values
        ends.append(RealismConfig.model_validate(sections))
    return ends[0], ends[1]


class CommissioningDraw(_Model):
    """How each robot instance is commissioned before its detectors are calibrated (``mrr excite``, then
    ``mrr identify`` on the instance's own samples: :mod:`experiments.commissioning`)."""

    duration: PositiveFloat = Field(default=120.0, description="the excitation run, and as long a validation run [s]")
    period: PositiveFloat = Field(default=20.0, description="the excitation's base period [s]")
    harmonics: Annotated[int, Field(ge=1, le=20)] = Field(default=5, description="per joint")
    max_velocity: PositiveFloat = Field(default=2.0, description="[rad/s]")
    max_acceleration: PositiveFloat = Field(default=8.0, description="[rad/s^2]")
    substeps: Annotated[int, Field(ge=1, le=1000)] = Field(
        default=16,
        description="the plant's sub-steps per sample in the excitation, finer than the study's other runs (the "
        "scenario's 4): what is identified is the robot, not the integrator (fewer read as inertia)",
    )


class RobotDraw(_Model):
    """One robot of the study and how its runs are drawn.

    Without ``instances`` every run draws a truth of its own (model error and truth models), and every
    detector is calibrated once per robot. With ``instances: N`` the robot is N robots of one design: each
    instance draws one truth, shared by all its runs; each gets ``calibration_runs`` runs and calibrates
    its own detectors on them, as each robot's user would; the report's runs are dealt round among them.
    With ``commissioning`` too, each instance's detectors know the robot file identified from its own
    excitation, not the shipped one (the controller keeps the shipped file, as on a real robot).

    ``conditions`` (instead of ``realism``) names several truths of the plant, each a realism draw (``{}``: the
    eq (4)-(6) truth): the runs, or with ``instances`` the instances (``instances`` of each condition), are
    dealt round among them, and the figures at matched false-alarm rates come per condition and pooled.
    """

    robot: str = Field(description="robot file (relative to the study file, else the shipped configs)")
    motion: MotionDraw = Field(default_factory=MotionDraw)
    payload: PayloadDraw | None = None
    mismatch: MismatchDraw = Field(default_factory=MismatchDraw)
    noise: NoiseDraw = Field(default_factory=NoiseDraw)
    realism: RealismDraw | None = Field(
        default=None,
        description="the plant's truth models (mrr_contract.realism), per module: each field a value or a "
        "{low, high} range drawn uniformly, each module and run its own draw",
    )
    fault_runs: Annotated[int, Field(ge=0)] = Field(default=150, description="runs with one fault each")
    two_fault_runs: Annotated[int, Field(ge=0)] = Field(
        default=0,
        description="runs with two real faults on two modules, the second `faults.second_after` after the first "
        "(the supervisor's attribution: both are primary)",
    )
    instances: Annotated[int, Field(ge=1)] | None = Field(
        default=None, description="robot instances, each one truth shared by its runs and its own calibration"
    )
    commissioning: CommissioningDraw | None = Field(
        default=None, description="identify each instance's robot file from its own excitation (needs instances)"
    )
    conditions: dict[str, RealismDraw] | None = Field(
        default=None,
        min_length=1,
        description="named truths of the plant, each a realism draw ({}: eq (4)-(6)); runs or instances dealt "
        "round among them",
    )

    @model_validator(mode="after")
    def _commissioned_instances(self) -> RobotDraw:
        if self.commissioning is not None and self.instances is None:
            raise ValueError("commissioning is per robot instance: set instances too")
        if self.conditions is not None and self.realism is not None:
            raise ValueError("give the realism per condition (conditions), or one realism for every run, not both")
        return self

    @field_validator("conditions")
    @classmethod
    def _conditions_valid(cls, v: dict[str, RealismDraw] | None) -> dict[str, RealismDraw] | None:
        for name, spec in (v or {}).items():
            if not name.strip() or name == POOLED_CONDITION:
                raise ValueError(f"a condition's name must be non-empty and not {POOLED_CONDITION!r} (got {name!r})")
            try:
                realism_bounds(spec)
            except ValueError as exc:
                raise ValueError(f"condition {name!r}: {exc}") from None
        return v

    def realism_conditions(self) -> list[tuple[str | None, RealismDraw | None]]:
        """The truths runs are dealt among: the named conditions, or one: eq (4)-(6) unnamed (the figures say "in
        class"), or this robot's ``realism`` as "realism" (not in the class, so not named so)."""
        if self.conditions is None:
            return [(None if self.realism is None else "realism", self.realism)]
        return [(name, spec or None) for name, spec in self.conditions.items()]

    def instance_count(self) -> int:
        """Instances in all (``instances`` of each condition), or 0 when every run draws its own truth."""
        return (self.instances or 0) * len(self.realism_conditions())

    @field_validator("realism")
    @classmethod
    def _realism_valid(cls, v: RealismDraw | None) -> RealismDraw | None:
        if v is not None:
            realism_bounds(v)
        return v


class FaultDraw(_Model):
    """The faults of the fault runs: kind, size, module and onset drawn uniformly; some end."""

    sizes: dict[FaultKind, list[FiniteFloat]] = Field(
        description="per kind: ramp rate [tau_ref/s], saturation level and bias size [tau_ref], gain_loss gain, "
        "free_swing any one value"
    )
    onset: _Range = Field(description="[s] after the run's start")
    ending: Fraction = Field(default=0.3, description="share of faults that end")
    lasting: _Range = Field(
        default_factory=lambda: _Range(low=0.5, high=3.0), description="how long an ending fault lasts [s]"
    )
    second_after: _Range = Field(
        default_factory=lambda: _Range(low=0.0, high=3.0),
        description="a two-fault run's second onset after its first [s] (its kind, size and ending drawn as any)",
    )

    @model_validator(mode="after")
    def _sizes(self) -> FaultDraw:
        empty = [k for k, v in self.sizes.items() if not v]
        if empty or not self.sizes:
            raise ValueError(f"every kind needs at least one size (empty: {empty or 'all'})")
        gains = self.sizes.get("gain_loss", [])
        if any(not 0.0 <= g < 1.0 for g in gains):
            raise ValueError(f"gain_loss gains must be in [0, 1): {gains}")
        if any(s <= 0.0 for k in ("ramp", "saturation", "bias") for s in self.sizes.get(k, [])):
            raise ValueError("ramp, saturation and bias sizes must be > 0 (a bias's sign is drawn)")
        return self


class CandidateConfig(_Model):
    """A detector the study compares: a detector file and settings that override its defaults."""

    base: str = Field(
        default="detectors/paper_settings.yaml", description="detector file (uncalibrated), as `mrr calibrate` takes"
    )
    settings: dict[str, object] = Field(default_factory=dict, description="DetectorSettings fields to override")
    tail_hours: Annotated[float, Field(gt=0.0)] | None = Field(
        default=None,
        description="rho_c from a tail model of the calibration runs for this return period per module [h] "
        "(`mrr calibrate --tail-hours`); none: the study's margin on their maximum",
    )
    description: str = ""


class StudyConfig(_Model):
    """A Monte-Carlo evaluation: robots, how their runs are drawn, the faults and the detectors."""

    name: str = "study"
    seed: Annotated[int, Field(ge=0)] = 0
    rate: PositiveFloat = Field(default=1000.0, description="sample rate [Hz]")
    calibration_runs: Annotated[int, Field(ge=1)] = Field(
        default=8, description="fault-free runs per robot (per instance, for a robot drawn as instances)"
    )
    calibration_duration: PositiveFloat = Field(default=40.0, description="[s]")
    margin: Annotated[float, Field(gt=1.0)] = Field(default=1.5, description="rho_c = margin x max |e| after t_c")
    rho_floor: NonNegativeFloat | None = Field(
        default=None,
        description="the least rho_c of every candidate, the same for all [Nm] (none: each detector's own, "
        "bounded's epsilon alone, as the in-class study ran)",
    )
    fault_free_hours: NonNegativeFloat = Field(default=1.0, description="fault-free monitoring per robot [h]")
    fault_free_duration: PositiveFloat = Field(default=120.0, description="[s] per fault-free run")
    fault_duration: PositiveFloat = Field(default=25.0, description="[s] per fault run")
    margins: list[PositiveFloat] = Field(
        default_factory=lambda: [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.25, 1.5, 2.0, 3.0, 5.0],
        min_length=1,
        description="threshold factors on rho_c for the ROC (1 is the calibrated detector)",
    )
    robots: dict[str, RobotDraw] = Field(min_length=1)
    faults: FaultDraw
    candidates: dict[str, CandidateConfig] = Field(min_length=1)

    @model_validator(mode="after")
    def _checks(self) -> StudyConfig:
        if 1.0 not in self.margins:
            raise ValueError("margins must include 1.0 (the calibrated threshold)")
        if self.margins != sorted(self.margins):
            raise ValueError("margins must be increasing")
        if self.faults.onset.high >= self.fault_duration:
            raise ValueError(f"faults.onset.high {self.faults.onset.high} is not before fault_duration")
        latest = self.faults.onset.high + self.faults.second_after.high
        if any(r.two_fault_runs for r in self.robots.values()) and latest >= self.fault_duration:
            raise ValueError(
                f"a two-fault run's second onset may come at {latest} s (faults.onset.high + "
                f"faults.second_after.high), not before fault_duration {self.fault_duration}"
            )
        return self


QUICK_SHARE = 0.05  # of a study's fault-free hours and fault runs that its quick draw keeps


def quick_study(study: StudyConfig) -> StudyConfig:
    """A smaller draw of the same study, for a look in a few minutes (``mrr evaluate --quick``): a twentieth of its
    fault-free hours and of its fault runs (at least one per condition), one instance per condition, calibration
    runs of at most 60 s and excitations of at most 60 s. Every robot, condition, candidate and fault kind stays; its
    figures are of a draw that small (the report's intervals say how wide)."""
    robots = {}
    for key, entry in study.robots.items():
        conditions = max(1, len(entry.realism_conditions()))
        update: dict[str, object] = {"fault_runs": max(conditions, math.ceil(entry.fault_runs * QUICK_SHARE))}
        if entry.two_fault_runs:
            update["two_fault_runs"] = max(conditions, math.ceil(entry.two_fault_runs * QUICK_SHARE))
        if entry.instances is not None:
            update["instances"] = 1
        if entry.commissioning is not None:
            c = entry.commissioning
            update["commissioning"] = c.model_copy(update={"duration": min(c.duration, 60.0)})
        robots[key] = entry.model_copy(update=update)
    return study.model_copy(
        update={
            "name": f"{study.name}-quick",
            "fault_free_hours": study.fault_free_hours * QUICK_SHARE,
            "calibration_duration": min(study.calibration_duration, 60.0),
            "robots": robots,
        }
    )


def load_study_config(path: str | Path | None = None) -> StudyConfig:
    """Load a study file (default: the shipped ``studies/default.yaml``); robot and detector paths are
    resolved relative to the file, else among the shipped configs."""
    p = Path(path) if path is not None else default_config_path("studies/default.yaml")
    cfg: StudyConfig = _validate(StudyConfig, load_yaml(p), str(p))

    def resolve(name: str) -> str:
        if Path(name).is_absolute():
            return name
        here = (p.parent / name).resolve()
        return str(here if here.exists() else default_config_path(name))

    robots = {k: r.model_copy(update={"robot": resolve(r.robot)}) for k, r in cfg.robots.items()}
    candidates = {k: c.model_copy(update={"base": resolve(c.base)}) for k, c in cfg.candidates.items()}
    return cfg.model_copy(update={"robots": robots, "candidates": candidates})
