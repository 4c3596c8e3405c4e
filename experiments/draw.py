"""The study's draw: every run's motion, payload, model error, noise and fault, from one seed.

Three independent streams per robot, spawned from the study's seed (:class:`numpy.random.SeedSequence`):
the calibration runs (fault-free), the fault-free report runs and the fault runs. A report run's
motion, payload, model error and noise seed are thus never a calibration run's; :func:`draw_study`
checks that no noise seed repeats anywhere. Fault sizes are kept relative to each module's reference
torque (:mod:`mrr_contract.study`) and made absolute by :func:`scenario_of` once the calibration runs
have given ``tau_ref``.

A robot drawn as ``instances`` (:class:`~mrr_contract.study.RobotDraw`) draws each instance's truth once,
from a stream of its own, and its runs share it; with ``commissioning``, each instance also gets an
excitation run and a validation run (:func:`excitation_motion`, seeds from another stream).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from module_agent.commissioning import design_excitation
from mrr_contract.config import RobotConfig, load_robot_config
from mrr_contract.kinds import FaultKind
from mrr_contract.realism import RealismConfig
from mrr_contract.scenario import (
    FaultConfig,
    FrictionScale,
    ModuleTruth,
    NoiseConfig,
    PayloadConfig,
    PlantConfig,
    ScenarioConfig,
    TrajectoryConfig,
)
from mrr_contract.study import CommissioningDraw, MotionDraw, RealismDraw, RobotDraw, StudyConfig

__all__ = [
    "DrawnFault",
    "Role",
    "RunSpec",
    "draw_motion",
    "draw_realism",
    "draw_study",
    "excitation_motion",
    "scenario_of",
    "unit_of",
]

Role = Literal["calibration", "fault_free", "fault", "two_faults", "excitation", "validation"]
# the roles every robot draws, each from a stream of its own (an instance's excitation and validation, and the
# two-fault runs, from streams apart: a study without them draws as before)
ROLES: tuple[Role, ...] = ("calibration", "fault_free", "fault")
REPORT_ROLES: tuple[Role, ...] = ("fault_free", "fault", "two_faults")


class DrawnFault(BaseModel):
    """A run's fault as drawn: ``size`` is relative (``tau_ref`` or, for gain_loss, the gain itself)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: FaultKind
    module: int
    onset: float = Field(description="[s]")
    end: float | None = Field(default=None, description="[s], none for a lasting fault")
    size: float = Field(description="ramp [tau_ref/s], saturation / bias [tau_ref] (bias signed), gain_loss gain")


class RunSpec(BaseModel):
    """One run of the study, all that makes it (with ``tau_ref`` for a fault's size)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    id: str
    robot: str = Field(description="the study's key of the robot")
    role: Role
    duration: float = Field(description="[s]")
    seed: int = Field(description="noise seed")
    noise: NoiseConfig
    trajectories: dict[int, TrajectoryConfig]
    plant: PlantConfig
    fault: DrawnFault | None = None
    second: DrawnFault | None = Field(default=None, description="a two-fault run's second fault, on another module")
    instance: int | None = Field(default=None, description="the robot instance whose truth the run has, if drawn so")
    condition: str | None = Field(default=None, description="the named truth of the plant (the robot's conditions)")


def unit_of(spec: RunSpec) -> str:
    """What a run is calibrated with: its robot's key, or ``robot#k`` for instance ``k`` (its own calibration)."""
    return spec.robot if spec.instance is None else f"{spec.robot}#{spec.instance}"


def excitation_motion(robot: RobotConfig, how: CommissioningDraw, seed: int = 0) -> dict[int, TrajectoryConfig]:
    """Each module's ``mrr excite`` design as a scenario's motion (its Fourier series as sines)."""
    return design_excitation(
        robot,
        period=how.period,
        harmonics=how.harmonics,
        max_velocity=how.max_velocity,
        max_acceleration=how.max_acceleration,
        seed=seed,
    ).trajectories()


def draw_motion(rng: np.random.Generator, draw: MotionDraw, joint_range: list[float] | None) -> TrajectoryConfig:
    """A sum of ``draw.components`` sines whose ``q_d`` stays in the joint range and whose ``|qd_d|``,
    ``|qdd_d|`` stay below the draw's bounds (each bound holds for any phases: it caps the sum of the
    components' peaks)."""
    lo, hi = joint_range if joint_range is not None else (-draw.default_range, draw.default_range)
    half = 0.5 * (hi - lo) * draw.range_fraction
    k = draw.components
    w = np.exp(rng.uniform(math.log(draw.frequency.low), math.log(draw.frequency.high), k))
    weights = rng.uniform(0.2, 1.0, k)
    # the largest common scale s with sum(s a) <= half, sum(s a w) <= v_max, sum(s a w^2) <= a_max
    s = min(
        half / weights.sum(), draw.max_velocity / (weights * w).sum(), draw.max_acceleration / (weights * w * w).sum()
    )
    amplitudes = s * weights
    room = max(0.0, half - float(amplitudes.sum()))  # what the amplitudes leave of the half-range, for the offset
    offset = 0.5 * (lo + hi) + rng.uniform(-room, room)
    return TrajectoryConfig(
        amplitudes=[float(a) for a in amplitudes],
        frequencies=[float(x) for x in w],
        phases=[float(p) for p in rng.uniform(0.0, 2.0 * math.pi, k)],
        offset=float(offset),
    )


def _truth(
    rng: np.random.Generator,
    entry: RobotDraw,
    ids: list[int],
    realism_rng: np.random.Generator,
    spec: RealismDraw | None,
) -> dict[int, ModuleTruth]:
    m = entry.mismatch

    def factor(spread: float) -> float:
        return float(rng.uniform(1.0 - spread, 1.0 + spread))

    return {
        mid: ModuleTruth(
            rotor_inertia=factor(m.rotor_inertia),
            friction=FrictionScale(
                B=factor(m.viscous),
                Fc=factor(m.coulomb),
                Fs=factor(m.stribeck),
                Ftau=factor(m.stribeck),
                g1=factor(m.load),
                g2=factor(m.load),
            ),
            link_mass=factor(m.link_mass),
            realism=None if spec is None else draw_realism(realism_rng, spec),
        )
        for mid in ids
    }


def draw_realism(rng: np.random.Generator, spec: RealismDraw) -> RealismConfig:
    """One module's truth models from a study's realism draw: each ``{low, high}`` drawn uniformly."""
    sections = {
        name: {
            field: float(rng.uniform(v["low"], v["high"])) if isinstance(v, dict) else v for field, v in fields.items()
        }
        for name, fields in spec.items()
    }
    return RealismConfig.model_validate(sections)


def _payloads(rng: np.random.Generator, entry: RobotDraw, duration: float) -> list[PayloadConfig]:
    p = entry.payload
    if p is None or rng.uniform() >= p.probability:
        return []
    at = float(rng.uniform(0.1, 0.6) * duration)
    until = float(rng.uniform(at + 0.1 * duration, duration)) if rng.uniform() < p.release else None
    return [
        PayloadConfig(
            module=int(rng.choice(p.modules)),
            mass=float(rng.uniform(p.mass.low, p.mass.high)),
            com=list(p.com),
            at=at,
            until=until,
        )
    ]


def _fault(rng: np.random.Generator, study: StudyConfig, ids: list[int]) -> DrawnFault:
    f = study.faults
    kinds = sorted(f.sizes)
    kind: FaultKind = kinds[int(rng.integers(len(kinds)))]
    size = float(rng.choice(f.sizes[kind]))
    if kind == "bias" and rng.uniform() < 0.5:
        size = -size
    onset = float(rng.uniform(f.onset.low, f.onset.high))
    end = None
    if rng.uniform() < f.ending:
        end = _ending(study, onset, float(rng.uniform(f.lasting.low, f.lasting.high)))
    return DrawnFault(kind=kind, module=int(rng.choice(ids)), onset=onset, end=end, size=size)


def _ending(study: StudyConfig, onset: float, lasting: float) -> float | None:
    """A fault's end ``lasting`` [s] after its ``onset`` [s], or ``None`` (it lasts) where the run is over by then."""
    end = onset + lasting
    return end if end < study.fault_duration else None


def _count(study: StudyConfig, entry: RobotDraw, role: Role) -> int:
    if role == "calibration":
        # each instance calibrates its own detectors
        return study.calibration_runs * max(entry.instance_count(), 1)
    if role == "fault":
        return entry.fault_runs
    return math.ceil(study.fault_free_hours * 3600.0 / study.fault_free_duration) if study.fault_free_hours else 0


def _duration(study: StudyConfig, role: Role) -> float:
    return {
        "calibration": study.calibration_duration,
        "fault_free": study.fault_free_duration,
        "fault": study.fault_duration,
    }[role]


def draw_study(study: StudyConfig, robots: dict[str, RobotConfig] | None = None) -> list[RunSpec]:
    """Every run of ``study``, in a fixed order (robot, role, index; a commissioned robot's excitation and
    validation runs after its roles): the same seed gives the same list.

    Raises:
        ValueError: two runs share a noise seed (the streams are drawn apart: it would be a bug).
    """
    robots = robots or {key: load_robot_config(entry.robot) for key, entry in study.robots.items()}
    root = np.random.SeedSequence(study.seed)
    streams = root.spawn(len(study.robots) * len(ROLES))
    specs: list[RunSpec] = []
    for r_index, (key, entry) in enumerate(study.robots.items()):
        robot = robots[key]
        ids = [m.id for m in robot.modules]
        conditions = entry.realism_conditions()
        instances: list[dict[int, ModuleTruth]] = []
        if entry.instances is not None:
            # each instance's truth from streams of their own: its runs then draw as the per-run truths would;
            # instance k has condition k mod C
            rng = np.random.default_rng([study.seed, r_index, 0x1257])
            realism_rng = np.random.default_rng([study.seed, r_index, 0x1257, 0x7EA1])
            instances = [
                _truth(rng, entry, ids, realism_rng, conditions[k % len(conditions)][1])
                for k in range(entry.instance_count())
            ]
        for role_index, role in enumerate(ROLES):
            rng = np.random.default_rng(streams[r_index * len(ROLES) + role_index])
            # the truth models from a stream of their own: a study without them draws exactly as before
            realism_rng = np.random.default_rng([study.seed, r_index, role_index, 0x7EA1])
            duration = _duration(study, role)
            for k in range(_count(study, entry, role)):
                specs.append(_run(rng, realism_rng, study, key, entry, robot, role, k, duration, instances, conditions))
        if entry.two_fault_runs:
            # from streams of their own, after the roles: a study without them draws exactly as before
            rng = np.random.default_rng([study.seed, r_index, 0x2F])
            realism_rng = np.random.default_rng([study.seed, r_index, 0x2F, 0x7EA1])
            for k in range(entry.two_fault_runs):
                specs.append(
                    _run(
                        rng, realism_rng, study, key, entry, robot, "two_faults", k, study.fault_duration, instances,
                        conditions,
                    )
                )  # fmt: skip
        if entry.commissioning is not None:
            names = [conditions[k % len(conditions)][0] for k in range(len(instances))]
            specs += _commissioning_runs(study, key, r_index, entry, entry.commissioning, robot, instances, names)
    seeds = [s.seed for s in specs]
    if len(set(seeds)) != len(seeds):
        raise ValueError("two runs of the draw share a noise seed")
    return specs


def _run(
    rng: np.random.Generator,
    realism_rng: np.random.Generator,
    study: StudyConfig,
    key: str,
    entry: RobotDraw,
    robot: RobotConfig,
    role: Role,
    k: int,
    duration: float,
    instances: list[dict[int, ModuleTruth]],
    conditions: list[tuple[str | None, RealismDraw | None]],
) -> RunSpec:
    """Run ``k`` of ``role``: its seed, noise, motion, truth (its instance's, or its own), payloads and faults, drawn
    from ``rng`` in that order (the realism from ``realism_rng``)."""
    ids = [m.id for m in robot.modules]
    nz = entry.noise
    instance = k % len(instances) if instances else None
    condition = conditions[(k if instance is None else instance) % len(conditions)]
    seed = int(rng.integers(2**31 - 1))
    noise = NoiseConfig(
        velocity=float(rng.uniform(nz.velocity.low, nz.velocity.high)),
        torque=float(rng.uniform(nz.torque.low, nz.torque.high)),
    )
    trajectories = {m.id: draw_motion(rng, entry.motion, m.joint_range) for m in robot.modules}
    truth = _truth(rng, entry, ids, realism_rng, condition[1]) if instance is None else instances[instance]
    payloads = _payloads(rng, entry, duration)
    fault = _fault(rng, study, ids) if role in ("fault", "two_faults") else None
    second = _second(rng, study, ids, fault) if role == "two_faults" and fault is not None else None
    return RunSpec(
        id=f"{key}/{role}/{k:04d}",
        robot=key,
        role=role,
        duration=duration,
        seed=seed,
        noise=noise,
        trajectories=trajectories,
        plant=PlantConfig(modules=truth, payloads=payloads),
        fault=fault,
        second=second,
        instance=instance,
        condition=condition[0],
    )


def _second(rng: np.random.Generator, study: StudyConfig, ids: list[int], first: DrawnFault) -> DrawnFault:
    """A second fault on another module, ``faults.second_after`` after the first; its kind, size and end drawn as
    :func:`_fault` draws them (an intermittent one among them)."""
    drawn = _fault(rng, study, [m for m in ids if m != first.module])
    gap = study.faults.second_after
    onset = first.onset + float(rng.uniform(gap.low, gap.high))
    end = None if drawn.end is None else _ending(study, onset, drawn.end - drawn.onset)
    return drawn.model_copy(update={"onset": onset, "end": end})


def _commissioning_runs(
    study: StudyConfig,
    key: str,
    r_index: int,
    entry: RobotDraw,
    how: CommissioningDraw,
    robot: RobotConfig,
    instances: list[dict[int, ModuleTruth]],
    conditions: list[str | None],
) -> list[RunSpec]:
    """Each instance's excitation and validation run: the same motion, the instance's truth, no payload (one
    commissions an empty arm), noise of their own."""
    rng = np.random.default_rng([study.seed, r_index, 0xC0])
    motion = excitation_motion(robot, how)
    out = []
    for k, truth in enumerate(instances):
        for role in ("excitation", "validation"):
            nz = entry.noise
            out.append(
                RunSpec(
                    id=f"{key}#{k}/{role}",
                    robot=key,
                    role=role,
                    duration=how.duration,
                    seed=int(rng.integers(2**31 - 1)),
                    noise=NoiseConfig(
                        velocity=float(rng.uniform(nz.velocity.low, nz.velocity.high)),
                        torque=float(rng.uniform(nz.torque.low, nz.torque.high)),
                    ),
                    trajectories=motion,
                    plant=PlantConfig(modules=truth),
                    instance=k,
                    condition=conditions[k],
                )
            )
    return out


def scenario_of(spec: RunSpec, study: StudyConfig, tau_ref: dict[int, float]) -> ScenarioConfig:
    """The run as a scenario for :mod:`sim_bus`: its faults made absolute with their module's ``tau_ref`` [Nm]."""
    faults = []
    for f in (spec.fault, spec.second):
        if f is None:
            continue
        ref = tau_ref[f.module]
        values: dict[str, float] = {
            "ramp": {"rate": f.size * ref},
            "saturation": {"level": f.size * ref},
            "bias": {"size": f.size * ref},
            "gain_loss": {"gain": f.size},
        }.get(f.kind, {})
        faults.append(FaultConfig(module=f.module, kind=f.kind, onset=f.onset, end=f.end, **values))
    return ScenarioConfig(
        name=spec.id,
        robot=study.robots[spec.robot].robot,
        duration=spec.duration,
        rate=study.rate,
        seed=spec.seed,
        noise=spec.noise,
        trajectories=spec.trajectories,
        faults=faults,
        plant=spec.plant,
    )
