"""Commissioning inside each robot instance: what a user does with a robot before monitoring it.

An *instance* is one drawn truth of a robot (:mod:`experiments.draw`: its model error from the robot file
and its truth models). Its user has only the robot file and the robot, so the robot file its detectors know
is the one `mrr identify` gives from the instance's own samples (issue 21, item 1), not the truth plus
noise: `mrr excite`'s motion (:func:`experiments.draw.excitation_motion`) run on the instance, each module
identified from its own signals (:func:`module_agent.commissioning.identify_robot`) and validated on a
second run of the same motion with other noise, then written into the robot file as `mrr identify` writes
it (:func:`module_agent.commissioning.identified_robot`), standard errors included.

The controller keeps the robot file it was given, as on a real robot: only the detectors are commissioned.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from module_agent.commissioning import ModuleResult, identified_robot, identify_robot
from module_agent.core.identification import IdentificationSettings
from mrr_contract.config import RobotConfig
from mrr_contract.errors import StudyError
from mrr_contract.scenario import ScenarioConfig
from mrr_contract.study import CommissioningDraw
from sim_bus.batch import simulate_batch

from .draw import RunSpec, unit_of

__all__ = ["Commissioned", "commission"]

Progress = Callable[[str], None]


@dataclass(frozen=True)
class Commissioned:
    """One instance's commissioning: the robot file its detectors use, and each module's identification."""

    robot: RobotConfig
    results: dict[int, ModuleResult]


def _scenario(spec: RunSpec, robot: RobotConfig, how: CommissioningDraw, rate: float) -> ScenarioConfig:
    return ScenarioConfig(
        name=spec.id,
        robot=robot.source,
        duration=spec.duration,
        rate=rate,
        substeps=how.substeps,
        seed=spec.seed,
        noise=spec.noise,
        trajectories=spec.trajectories,
        plant=spec.plant,
    )


def commission(
    robot: RobotConfig,
    runs: Sequence[tuple[RunSpec, RunSpec]],
    how: CommissioningDraw,
    rate: float = 1000.0,
    settings: IdentificationSettings | None = None,
    progress: Progress | None = None,
) -> dict[str, Commissioned]:
    """Each instance's ``(excitation, validation)`` runs simulated (together), its modules identified from the first and
    validated on the second (see the module's docstring); keyed by the instance (:func:`~experiments.draw.unit_of`).

    Args:
        robot: the robot file the user starts from (the controller's, and the identification's nominal values).
        runs: per instance, its excitation run and its validation run (the draw's).
        how: the excitation's design and the plant's sub-steps.
        rate: sample rate [Hz].
    Raises:
        StudyError: an instance's plant diverged under its excitation (named, with why).
        ConfigError: a module that cannot be identified from its excitation (``mrr identify``'s error, naming it).
    """
    settings = settings or IdentificationSettings()
    if progress is not None:
        progress(f"commissioning {len(runs)} instance(s): {how.duration:.0f} s of excitation each, as much to validate")
    # the excitation runs and then their validation runs, in one batch (the plant's loop is paid once)
    specs = [a for a, _ in runs] + [b for _, b in runs]
    res = simulate_batch([_scenario(spec, robot, how, rate) for spec in specs], robot)
    stopped = {specs[r].id: why for r, why in res.diverged.items()}
    if stopped:
        raise StudyError(f"the excitation diverged on {len(stopped)} run(s): {stopped}")
    out: dict[str, Commissioned] = {}
    for r, (excitation, validation) in enumerate(runs):
        results = identify_robot([res.log(r)], robot, settings, validation_logs=[res.log(len(runs) + r)])
        source = f"{excitation.id} ({excitation.duration:.0f} s of mrr excite's motion, noise seed {excitation.seed})"
        out[unit_of(excitation)] = Commissioned(identified_robot(robot, results, [source], [validation.id]), results)
        if progress is not None:
            progress(f"  {unit_of(excitation)}: identified ({r + 1}/{len(runs)})")
    return out
