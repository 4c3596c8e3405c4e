"""Commissioning from a robot's own data: ``mrr excite`` designs the motion, ``mrr identify`` reads the logs.

The numerics are the core's (:mod:`module_agent.core.excitation`, :mod:`module_agent.core.identification`);
this module turns robot files and sample logs into their inputs and their results back into a robot file:
each module's friction and rotor inertia as identified, with an ``identification`` block (standard errors,
what was refused and why, the validation on logs kept out, eq (30)'s structural term) that the ``bounded``
detector's ``uncertainty_sigmas`` reads.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray

from mrr_contract.config import (
    IdentificationRecord,
    ModuleConfig,
    RobotConfig,
    ValidationRecord,
)
from mrr_contract.errors import ConfigError
from mrr_contract.logs import SampleLog
from mrr_contract.scenario import TrajectoryConfig

from .compiled import identification_kernels
from .core.excitation import ExcitationLimits, FourierSeries, design_joint, harmonics_of
from .core.identification import (
    Identification,
    IdentificationSettings,
    ModuleSignals,
    Nominal,
    Validation,
    identify,
    kernels_in_use,
    validate,
)

__all__ = [
    "ExcitationDesign",
    "ModuleResult",
    "design_excitation",
    "dump_robot",
    "excitation_table",
    "identified_robot",
    "identify_robot",
    "nominal_of",
    "signals_of",
]

F64 = NDArray[np.float64]
# a gap longer than this between two samples of a module splits its log into stretches (the filters start anew)
MAX_GAP = 0.05
# the identification's parameters as a robot file names them
RECORD_NAMES = {"M": "rotor_inertia", "G1": "g1", "G2": "g2"}


def nominal_of(module: ModuleConfig) -> Nominal:
    """What the robot file says of a module, as the identification's starting point."""
    f = module.friction
    return Nominal(
        M=module.rotor_inertia * module.gear_ratio,
        gear_ratio=module.gear_ratio,
        B=f.B,
        Fc=f.Fc,
        Fs=f.Fs,
        Ftau=f.Ftau,
        g1=f.g1,
        g2=f.g2,
    )


def signals_of(log: SampleLog, module: int, max_gap: float = MAX_GAP) -> list[ModuleSignals]:
    """One module's samples of ``log`` in time order, split where two samples are more than ``max_gap`` [s] apart."""
    rows = log.rows_of(module)
    if rows.size == 0:
        return []
    t = log.t[rows]
    order = np.argsort(t, kind="stable")
    rows, t = rows[order], t[order]
    cuts = np.flatnonzero(np.diff(t) > max_gap) + 1
    out = []
    for k, part in enumerate(np.split(np.arange(rows.size), cuts)):
        r = rows[part]
        name = log.path if not cuts.size else f"{log.path} (stretch {k + 1})"
        out.append(ModuleSignals(log.t[r], log.qd[r], log.tau_s[r], log.tau_cmd[r], source=name))
    return out


@dataclass(frozen=True)
class ModuleResult:
    """One module's identification and its validation on the logs kept out (None when none was)."""

    module: int
    identification: Identification
    validation: Validation | None


def identify_robot(
    logs: Sequence[SampleLog],
    robot: RobotConfig,
    settings: IdentificationSettings,
    validation_logs: Sequence[SampleLog] = (),
    modules: Sequence[int] | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[int, ModuleResult]:
    """Identify each module of ``robot`` (or of ``modules``) from its own signals in ``logs``.

    Raises:
        ConfigError: a module asked for is not in the robot file, or no log has its samples.
    """
    ids = [m.id for m in robot.modules]
    wanted = list(modules) if modules is not None else ids
    unknown = [m for m in wanted if m not in ids]
    if unknown:
        raise ConfigError(robot.source, [("modules", f"no module {m} (the robot has {ids})") for m in unknown])
    # identification's loops compiled with numba (a dependency; the same results, to rounding)
    with kernels_in_use(identification_kernels()):
        return _identify_modules(logs, robot, settings, validation_logs, wanted, progress)


def _identify_modules(
    logs: Sequence[SampleLog],
    robot: RobotConfig,
    settings: IdentificationSettings,
    validation_logs: Sequence[SampleLog],
    wanted: Sequence[int],
    progress: Callable[[str], None] | None,
) -> dict[int, ModuleResult]:
    out: dict[int, ModuleResult] = {}
    for mid in wanted:
        segs = [s for log in logs for s in signals_of(log, mid)]
        if not segs:
            raise ConfigError(
                "mrr identify", [(f"module {mid}", f"no samples of it in {', '.join(lg.path for lg in logs)}")]
            )
        if progress is not None:
            progress(f"module {mid}: {sum(s.t.size for s in segs)} samples in {len(segs)} stretch(es)")
        nom = nominal_of(robot.module(mid))
        try:
            found = identify(segs, nom, settings)
        except ValueError as exc:
            raise ConfigError("mrr identify", [(f"module {mid}", str(exc))]) from None
        checked = None
        held = [s for log in validation_logs for s in signals_of(log, mid)]
        if held:
            try:
                checked = validate(held, nom, found)
            except ValueError as exc:
                raise ConfigError("mrr identify", [(f"module {mid} validation", str(exc))]) from None
        out[mid] = ModuleResult(mid, found, checked)
    return out


def identified_robot(
    robot: RobotConfig,
    results: dict[int, ModuleResult],
    sources: Sequence[str],
    validation_sources: Sequence[str] = (),
) -> RobotConfig:
    """``robot`` with each identified module's friction and rotor inertia replaced, and its record added."""
    created = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    data = robot.model_dump(exclude_none=True)
    for k, m in enumerate(robot.modules):
        res = results.get(m.id)
        if res is None:
            continue
        found, checked = res.identification, res.validation
        est = found.estimates
        entry = data["modules"][k]
        friction = dict(entry["friction"])
        friction |= {name: float(est[name].value) for name in ("B", "Fc", "Fs", "Ftau")}
        load = found.load_factors()
        friction |= {name: float(load[name][0]) for name in ("g1", "g2")}
        # the parameters stay physical: a value pushed below 0 by noise is not a friction
        friction = {key: max(v, 0.0) for key, v in friction.items()}
        entry["friction"] = friction
        entry["rotor_inertia"] = float(est["M"].value) / m.gear_ratio
        se = {name: float(est[name].std_error) for name in ("B", "Fc", "Fs", "Ftau")}
        se |= {name: float(load[name][1]) for name in ("g1", "g2")}
        se["rotor_inertia"] = float(est["M"].std_error) / m.gear_ratio
        refused = {RECORD_NAMES.get(n, n): e.refused for n, e in est.items() if e.refused}
        previous = {name: float(getattr(m.friction, name)) for name in ("B", "Fc", "Fs", "Ftau", "g1", "g2")}
        previous["rotor_inertia"] = m.rotor_inertia
        validation = None
        if checked is not None:
            validation = ValidationRecord(
                samples=checked.samples,
                rms=checked.rms,
                p99=checked.p99,
                p999=checked.p999,
                max_abs=checked.max_abs,
                iat_ratio=checked.iat_ratio,
            )
        record = IdentificationRecord(
            method=found.method,
            created=created,
            sources=list(sources),
            validation_sources=list(validation_sources),
            alpha=found.settings.alpha,
            beta=found.settings.beta,
            std_error=se,
            refused=refused,
            previous=previous,
            samples=found.samples,
            effective_samples=found.effective_samples,
            residual_rms=found.residual_rms,
            iat_ratio=found.iat_ratio,
            validation=validation,
            structural=checked.structural if checked is not None else found.residual_p999,
        )
        entry["identification"] = record.model_dump(exclude_none=True)
    out = RobotConfig.model_validate(data)
    out._source = robot.source
    return out


def dump_robot(robot: RobotConfig, path: str | Path, header: str = "") -> str:
    """YAML text of ``robot`` as it will sit at ``path`` (its URDF's path relative to it), ``header`` as comments."""
    data = robot.model_dump(exclude_none=True)
    if robot.urdf is not None:
        data["urdf"] = os.path.relpath(robot.urdf, Path(path).resolve().parent)
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=110)
    comments = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return comments + text


# ---------------------------------------------------------------- excitation
@dataclass(frozen=True)
class ExcitationDesign:
    """Every module's excitation: its Fourier series and its regressor's condition number."""

    series: dict[int, FourierSeries]
    condition: dict[int, float]
    period: float

    def trajectories(self) -> dict[int, TrajectoryConfig]:
        """Each module's series as a scenario's motion (sums of sines: :meth:`FourierSeries.sines`)."""
        out = {}
        for mid, s in self.series.items():
            amplitudes, frequencies, phases = s.sines()
            out[mid] = TrajectoryConfig(amplitudes=amplitudes, frequencies=frequencies, phases=phases, offset=s.offset)
        return out


def design_excitation(
    robot: RobotConfig,
    period: float = 20.0,
    harmonics: int = 5,
    max_velocity: float = 2.0,
    max_acceleration: float = 8.0,
    range_fraction: float = 0.8,
    default_range: float = 1.5,
    seed: int = 0,
    starts: int = 8,
    progress: Callable[[str], None] | None = None,
) -> ExcitationDesign:
    """An excitation for each module of ``robot`` (see :mod:`module_agent.core.excitation`): a Fourier series of
    base period ``period`` [s], ``harmonics`` of its own per joint, within ``range_fraction`` of its joint range
    (``+-default_range`` where the robot file gives none) and the velocity, acceleration and torque limits."""
    if period <= 0.0 or harmonics < 1 or max_velocity <= 0.0 or max_acceleration <= 0.0:
        raise ValueError("period, harmonics, max_velocity and max_acceleration must be > 0")
    rng = np.random.default_rng(seed)
    n = len(robot.modules)
    base = 2.0 * math.pi / period
    series: dict[int, FourierSeries] = {}
    cond: dict[int, float] = {}
    for k, m in enumerate(robot.modules):
        lo, hi = m.joint_range if m.joint_range is not None else (-default_range, default_range)
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * range_fraction
        f = m.friction
        lim = ExcitationLimits(
            lower=mid - half,
            upper=mid + half,
            max_velocity=max_velocity,
            max_acceleration=max_acceleration,
            torque_limit=m.torque_limit,
            M=m.rotor_inertia * m.gear_ratio,
            B=f.B,
            Fc=f.Fc,
            Fs=f.Fs,
        )
        try:
            series[m.id], cond[m.id] = design_joint(
                lim, f.Ftau, base, harmonics_of(k, n, harmonics), rng, starts=starts, points=1000
            )
        except ValueError as exc:
            raise ConfigError(robot.source, [(f"modules.{k}", str(exc))]) from None
        if progress is not None:
            progress(f"module {m.id}: condition number {cond[m.id]:.3g}")
    return ExcitationDesign(series, cond, period)


def excitation_table(
    design: ExcitationDesign, duration: float, rate: float
) -> tuple[F64, dict[int, tuple[F64, F64, F64]]]:
    """The design sampled at ``rate`` [Hz] over ``duration`` [s]: times and each module's ``(q, qd, qdd)``."""
    t = np.arange(round(duration * rate) + 1, dtype=np.float64) / rate
    return t, {mid: s.evaluate(t) for mid, s in design.series.items()}
