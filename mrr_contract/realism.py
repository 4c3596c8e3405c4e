"""What the simulated plant does that the detector's model does not: the plant's own truth models.

The detector, the controllers and :mod:`mrr_contract.friction` know eq (4)-(6). A plant that computes its
truth with the same function tests a detector only inside its own model class: an error of the model's form
and a bound of the same form cancel by construction. These settings choose the simulated plant's truth
(:mod:`sim_bus.truth` computes it, with code of its own): per robot file (``realism:``, every module), per
scenario (``plant.realism``) and per module (``plant.modules.<id>.realism``), each layer overriding the one
before field by field (:func:`merge_realism`). Absent, every section is the in-class truth: eq (4)-(6) at the
plant's parameters, a sensor that reads the true torque plus Gaussian noise, a velocity with Gaussian noise,
sample times exactly on the grid.

Where each form and size comes from (docs/realism.md says more):

- ``friction``: LuGre (Canudas de Wit, Olsson, Astrom, Lischinsky, IEEE TAC 40(3), 1995): a bristle state
  with presliding and hysteresis, and a Stribeck curve ``exp(-|v / vs|^delta)`` whose exponent need not be
  eq (4)'s 2 (Olsson et al., "Friction models and friction compensation", Eur. J. Control 1998, give 0.5 to 2).
  Presliding of harmonic drives: 1e-4 to 1e-3 rad at the joint.
- ``thermal``: a module's temperature warms up from its start with a time constant of minutes and drifts
  slowly over hours; viscous and Coulomb friction fall as the lubricant warms, by a factor of 2 or more
  between a cold start and operating temperature (Bittencourt, Wernholt, Sander-Tavallaey, Brogardh, IROS
  2010); ``exp(-c dT)`` with c = 0.016/K gives 1.5 over 25 K.
- ``ripple``: harmonic drives' torque ripple twice per wave-generator revolution and once per output
  revolution (Tuttle and Seering 1996; Taghirad and Belanger 1998).
- ``actuator``: the torque constant off its datasheet value, and falling with the magnets' temperature
  (NdFeB remanence about -0.1 %/K).
- ``torque_sensor``: strain-gauge gain error of 1-2 %, an offset and its thermal drift, slow creep.
- ``encoder``: velocity from the difference of motor encoder counts over one sample, instead of Gaussian noise.
- ``timing``: stamp jitter and samples lost on the way.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field

from ._fields import FiniteFloat, NonNegativeFloat, PositiveFloat, _Model

__all__ = [
    "ActuatorTruth",
    "EncoderTruth",
    "FrictionTruth",
    "RealismConfig",
    "RippleTruth",
    "SECTIONS",
    "ThermalTruth",
    "TimingTruth",
    "TorqueSensorTruth",
    "merge_realism",
]

Fraction = Annotated[float, Field(ge=0.0, lt=1.0, allow_inf_nan=False)]


class FrictionTruth(_Model):
    """The friction's form: eq (4)-(6) (the model's own class) or LuGre with presliding and its own Stribeck shape.

    LuGre: ``dz/dt = v - sigma0 |v| z / g(v)``, ``F = sigma0 z + sigma1 exp(-(v / vs)^2) dz/dt + B v`` with
    ``g(v) = Fc g_L(tau_s) + Fs exp(-|v / vs|^delta)`` (``g_L`` the load factor of eq (6); ``Fc``, ``Fs``, ``B`` the
    plant's). Its steady state is ``g(v) sgn(v) + B v``: eq (4)'s when ``delta = 2`` and ``vs = 1 / sqrt(Ftau)``.
    """

    model: Literal["eq4", "lugre"] = Field(default="eq4", description="eq4: eq (4)-(6), in the model's class")
    presliding: PositiveFloat = Field(
        default=2e-4, description="lugre: Fc / sigma0, the bristles' deflection when sliding [rad, joint side]"
    )
    damping: NonNegativeFloat = Field(
        default=1.0, description="lugre: sigma1 = 2 damping sqrt(sigma0 M), a damping ratio of the presliding mode"
    )
    stribeck_shape: PositiveFloat = Field(default=2.0, description="lugre: delta in exp(-|v / vs|^delta) (eq 4: 2)")
    stribeck_velocity: PositiveFloat | None = Field(
        default=None, description="lugre: vs [rad/s]; none: 1 / sqrt(Ftau), eq (4)'s"
    )


class ThermalTruth(_Model):
    """A module's temperature ``dT(t)`` [K] from the one its robot file's friction holds at, and what it changes.

    ``dT(t) = operating + (start - operating) exp(-t / warm_up) + drift sin(2 pi t / drift_period + drift_phase)``;
    ``B`` scales as ``exp(-viscous dT)``, ``Fc`` and ``Fs`` as ``exp(-coulomb dT)``.
    """

    start: FiniteFloat = Field(default=0.0, description="dT at t = 0 [K] (a cold start: below 0)")
    operating: FiniteFloat = Field(default=0.0, description="dT the warm-up settles at [K]")
    warm_up: PositiveFloat = Field(default=600.0, description="the warm-up's time constant [s]")
    drift: NonNegativeFloat = Field(default=0.0, description="amplitude of a slow (ambient) drift [K]")
    drift_period: PositiveFloat = Field(default=14400.0, description="[s]")
    drift_phase: FiniteFloat = Field(default=0.0, description="[rad]")
    viscous: FiniteFloat = Field(default=0.016, description="B's temperature coefficient [1/K]")
    coulomb: FiniteFloat = Field(default=0.016, description="Fc's and Fs's temperature coefficient [1/K]")


class RippleTruth(_Model):
    """A harmonic drive's position-dependent torque on the rotor side, as fractions of the module's ``Fc``:
    ``Fc (wave_generator sin(2 gamma q + ...) + output sin(q + ...))``."""

    wave_generator: NonNegativeFloat = Field(default=0.0, description="twice per wave-generator revolution [Fc]")
    output: NonNegativeFloat = Field(default=0.0, description="once per output revolution [Fc]")
    wave_generator_phase: FiniteFloat = Field(default=0.0, description="[rad]")
    output_phase: FiniteFloat = Field(default=0.0, description="[rad]")


class ActuatorTruth(_Model):
    """The actuator delivers ``k(T) tau`` for a command ``tau``: ``k(T) = torque_constant (1 + temperature dT)``."""

    torque_constant: Annotated[float, Field(gt=0.5, lt=1.5, allow_inf_nan=False)] = Field(
        default=1.0, description="the delivered share of the command at dT = 0"
    )
    temperature: FiniteFloat = Field(default=-1e-3, description="its temperature coefficient [1/K] (NdFeB: -1e-3)")


class TorqueSensorTruth(_Model):
    """The joint torque sensor reads ``gain tau_s + offset + temperature dT + drift t`` (plus the scenario's noise)."""

    gain: Annotated[float, Field(gt=0.5, lt=1.5, allow_inf_nan=False)] = 1.0
    offset: FiniteFloat = Field(default=0.0, description="[Nm]")
    temperature: FiniteFloat = Field(default=0.0, description="the offset's thermal drift [Nm/K]")
    drift: FiniteFloat = Field(default=0.0, description="slow creep of the offset [Nm/h]")


class EncoderTruth(_Model):
    """The motor encoder: ``q`` is its count, ``qd`` the difference of two counts over the sample interval (the
    scenario's Gaussian velocity noise is then not added: the quantization is the velocity's error)."""

    counts: Annotated[int, Field(ge=16, le=1 << 24)] = Field(
        default=1 << 14, description="counts per motor revolution (after quadrature)"
    )


class TimingTruth(_Model):
    """The samples' stamps and their losses: each stamp off the sampling instant by Gaussian jitter (clipped to
    0.4 of the interval, so stamps keep their order), each sample lost on the way with probability ``drop``."""

    jitter: NonNegativeFloat = Field(default=0.0, description="standard deviation of a stamp's error [s]")
    drop: Fraction = Field(default=0.0, description="share of samples lost")


class RealismConfig(_Model):
    """The plant's truth models, each section optional (absent: the in-class truth)."""

    friction: FrictionTruth | None = None
    thermal: ThermalTruth | None = None
    ripple: RippleTruth | None = None
    actuator: ActuatorTruth | None = None
    torque_sensor: TorqueSensorTruth | None = None
    encoder: EncoderTruth | None = None
    timing: TimingTruth | None = None

    @property
    def in_class(self) -> bool:
        """True when nothing here takes the plant out of eq (4)-(6)'s class (every section absent or neutral)."""
        f = self.friction
        return (
            (f is None or f.model == "eq4")
            and (self.thermal is None or (self.thermal.start == self.thermal.operating == self.thermal.drift == 0.0))
            and (self.ripple is None or self.ripple.wave_generator == self.ripple.output == 0.0)
            and (self.actuator is None or self.actuator.torque_constant == 1.0)
            and (
                self.torque_sensor is None
                or (
                    self.torque_sensor.gain == 1.0
                    and self.torque_sensor.offset == 0.0
                    and self.torque_sensor.drift == 0.0
                )
            )
            and self.encoder is None
            and (self.timing is None or self.timing.jitter == self.timing.drop == 0.0)
        )


SECTIONS = tuple(RealismConfig.model_fields)


def merge_realism(*layers: RealismConfig | None) -> RealismConfig:
    """Later layers over earlier ones, field by field within each section (a layer's unset fields keep the
    earlier layer's values)."""
    merged: dict[str, dict[str, Any]] = {}
    for layer in layers:
        if layer is None:
            continue
        for name in SECTIONS:
            section = getattr(layer, name)
            if section is not None:
                merged[name] = {**merged.get(name, {}), **section.model_dump(exclude_unset=True)}
    return RealismConfig.model_validate(merged)
