"""Simulation scenarios: desired motion, controller gains, sensor noise, actuator faults, the plant's truth.

``configs/scenarios`` holds the shipped ones.

Pydantic models with ``extra="forbid"``, loaded from YAML like the robot and detector
files, with the same error messages (file, field, what is allowed).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import Field, model_validator

from ._fields import FiniteFloat, NonNegativeFloat, PositiveFloat, Vector3, _Model
from .config import _validate, default_config_path, load_yaml
from .kinds import FaultKind
from .realism import RealismConfig, merge_realism

__all__ = [
    "ControllerConfig",
    "FaultConfig",
    "FrictionScale",
    "ModuleTruth",
    "NoiseConfig",
    "PayloadConfig",
    "PlantConfig",
    "ScenarioConfig",
    "TrajectoryConfig",
    "load_scenario",
]


class TrajectoryConfig(_Model):
    """Desired joint motion ``q_d(t) = offset + sum_k A_k sin(w_k t + phi_k)``."""

    amplitudes: Annotated[list[FiniteFloat], Field(min_length=1)] = Field(description="[rad]")
    frequencies: Annotated[list[PositiveFloat], Field(min_length=1)] = Field(description="[rad/s]")
    phases: list[FiniteFloat] | None = Field(default=None, description="[rad] (default: zeros)")
    offset: FiniteFloat = Field(default=0.0, description="[rad]")

    @model_validator(mode="after")
    def _same_lengths(self) -> TrajectoryConfig:
        n = len(self.amplitudes)
        if len(self.frequencies) != n or (self.phases is not None and len(self.phases) != n):
            raise ValueError("amplitudes, frequencies and phases must have the same length")
        return self


class FaultConfig(_Model):
    """An actuator fault (paper Section IV) on one module from ``onset``, optionally ending at ``end``.

    - ``free_swing``: the actuator's output torque is 0;
    - ``ramp``: the output drifts from the command as ``rate (t - onset)``;
    - ``saturation``: the output is clipped to ``+-level``;
    - ``bias``: the output is the command less ``size``;
    - ``gain_loss``: the output is ``gain`` times the command.
    """

    module: Annotated[int, Field(ge=1)]
    kind: FaultKind
    onset: NonNegativeFloat = Field(description="T_f [s]")
    end: PositiveFloat | None = Field(default=None, description="[s], or none for a lasting fault")
    rate: FiniteFloat = Field(default=1.0, description="ramp drift rate [Nm/s] (rotor side)")
    level: PositiveFloat | None = Field(default=None, description="saturation level [Nm] (rotor side)")
    size: FiniteFloat = Field(default=0.0, description="bias: what the output lacks [Nm] (rotor side)")
    gain: Annotated[float, Field(ge=0.0, lt=1.0, allow_inf_nan=False)] = Field(
        default=0.5, description="gain_loss: the fraction of the command delivered"
    )

    @model_validator(mode="after")
    def _consistent(self) -> FaultConfig:
        if self.kind == "saturation" and self.level is None:
            raise ValueError("a saturation fault needs a level [Nm]")
        if self.kind == "bias" and self.size == 0.0:
            raise ValueError("a bias fault needs a non-zero size [Nm]")
        if self.end is not None and self.end <= self.onset:
            raise ValueError("end must be after onset")
        return self


class NoiseConfig(_Model):
    """Seeded sensor noise (standard deviations) and optional quantization (0 = off)."""

    velocity: NonNegativeFloat = Field(default=1e-3, description="encoder differentiation noise [rad/s]")
    torque: NonNegativeFloat = Field(default=1e-3, description="joint torque sensor noise [Nm]")
    velocity_quantum: NonNegativeFloat = Field(default=0.0, description="[rad/s]")
    torque_quantum: NonNegativeFloat = Field(default=0.0, description="[Nm]")


class ControllerConfig(_Model):
    """Decentralized joint-torque-sensing control (the paper's ref. [17]), the same gains on every module."""

    kp: PositiveFloat = Field(default=900.0, description="[1/s^2]")
    kd: PositiveFloat = Field(default=60.0, description="[1/s]")
    friction_feedforward: bool = Field(default=True, description="nominal friction at the desired velocity")
    feedforward_scale: Annotated[float, Field(ge=0.0, le=2.0, allow_inf_nan=False)] = Field(
        default=1.0,
        description="the share of the nominal friction fed forward: below 1 keeps a plant whose true friction is "
        "lower from being over-compensated (the measured load in eq (6) then feeds back and can run away)",
    )
    load_feedforward: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)] = Field(
        default=1.0,
        description="the share of the measured load tau_s / gamma fed forward: below 1 keeps an actuator that "
        "delivers more than its command (a torque constant above its datasheet's) from feeding the load back",
    )


class FrictionScale(_Model):
    """Factors on a module's friction parameters of eq (4)-(6) (1: as in the robot file)."""

    B: PositiveFloat = 1.0
    Fc: PositiveFloat = 1.0
    Fs: PositiveFloat = 1.0
    Ftau: PositiveFloat = 1.0
    g1: PositiveFloat = 1.0
    g2: PositiveFloat = 1.0


class ModuleTruth(_Model):
    """How one module's true plant differs from its robot-file entry, as factors (1: as in the file).

    The detector and the controller keep the robot file's values: this is the model error they face.
    """

    rotor_inertia: PositiveFloat = Field(default=1.0, description="factor on I_m")
    friction: FrictionScale = Field(default_factory=FrictionScale)
    link_mass: PositiveFloat = Field(default=1.0, description="factor on the link's mass and inertia")
    realism: RealismConfig | None = Field(
        default=None, description="this module's truth models, over the plant's and the robot file's (field by field)"
    )


class PayloadConfig(_Model):
    """A point mass the link of ``module`` carries from ``at`` until ``until``: picked up, then released."""

    module: Annotated[int, Field(ge=1)]
    mass: PositiveFloat = Field(description="[kg]")
    com: Vector3 = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="where, in the link's frame [m]")
    at: NonNegativeFloat = Field(default=0.0, description="picked up [s]")
    until: PositiveFloat | None = Field(default=None, description="released [s], or none: carried to the end")

    @model_validator(mode="after")
    def _after_pickup(self) -> PayloadConfig:
        if self.until is not None and self.until <= self.at:
            raise ValueError("until must be after at")
        return self


class PlantConfig(_Model):
    """The simulated plant's truth where it differs from the robot file the detector and controllers use."""

    modules: dict[Annotated[int, Field(ge=1)], ModuleTruth] = Field(default_factory=dict)
    payloads: list[PayloadConfig] = Field(default_factory=list)
    realism: RealismConfig | None = Field(
        default=None, description="every module's truth models, over the robot file's (mrr_contract.realism)"
    )
    coupling: bool = Field(
        default=True,
        description="the rotors' coupling with the links (eq (13)): physics the module's model leaves out; off, "
        "each rotor turns as if its module were the base (the model's class exactly)",
    )

    def realism_of(self, module: int, robot_default: RealismConfig | None = None) -> RealismConfig:
        """Module ``module``'s truth models: the robot file's, then this plant's, then the module's own."""
        own = self.modules.get(module)
        return merge_realism(robot_default, self.realism, own.realism if own is not None else None)


class ScenarioConfig(_Model):
    """One simulation run."""

    name: str = "scenario"
    robot: str | None = Field(default=None, description="robot file (relative to this file); default: the paper's")
    duration: PositiveFloat = Field(default=30.5, description="[s]")
    rate: PositiveFloat = Field(default=1000.0, description="sample rate [Hz]")
    substeps: Annotated[int, Field(ge=1, le=1000)] = Field(default=4, description="integration sub-steps per sample")
    seed: Annotated[int, Field(ge=0)] = 0
    noise: NoiseConfig = Field(default_factory=NoiseConfig)
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    trajectories: dict[Annotated[int, Field(ge=1)], TrajectoryConfig] = Field(
        default_factory=dict, description="per module id; modules not listed get a default sum of sines"
    )
    faults: list[FaultConfig] = Field(default_factory=list)
    plant: PlantConfig = Field(
        default_factory=PlantConfig, description="model mismatch and payloads (default: the robot file is the truth)"
    )


def load_scenario(path: str | Path) -> ScenarioConfig:
    """Load a scenario file; its ``robot`` path is resolved relative to the file."""
    p = Path(path)
    sc: ScenarioConfig = _validate(ScenarioConfig, load_yaml(p), str(p))
    if sc.robot is not None and not Path(sc.robot).is_absolute():
        candidate = (p.parent / sc.robot).resolve()
        if not candidate.exists():
            candidate = default_config_path(sc.robot)
        sc = sc.model_copy(update={"robot": str(candidate)})
    return sc
