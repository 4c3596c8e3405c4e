"""The actuator faults: one output per kind of the contract, active from the onset until the end."""

from __future__ import annotations

import pytest

from mrr_contract.errors import ConfigError
from mrr_contract.kinds import FAULT_KINDS
from mrr_contract.scenario import FaultConfig
from sim_bus.faults import OUTPUT, ActuatorFaults


def test_every_fault_kind_of_the_contract_has_an_output() -> None:
    assert set(OUTPUT) == set(FAULT_KINDS)


@pytest.mark.parametrize(
    ("fault", "t", "command", "applied"),
    [
        (FaultConfig(module=2, kind="free_swing", onset=1.0), 1.5, 0.3, 0.0),
        (FaultConfig(module=2, kind="ramp", onset=1.0, rate=2.0), 1.5, 0.3, 0.3 - 2.0 * 0.5),
        (FaultConfig(module=2, kind="saturation", onset=1.0, level=0.1), 1.5, 0.3, 0.1),
        (FaultConfig(module=2, kind="saturation", onset=1.0, level=0.1), 1.5, -0.3, -0.1),
        (FaultConfig(module=2, kind="free_swing", onset=1.0), 0.999, 0.3, 0.3),  # before the onset
        (FaultConfig(module=2, kind="free_swing", onset=1.0, end=2.0), 2.0, 0.3, 0.3),  # ended
    ],
)
def test_the_faulty_actuator_delivers(fault: FaultConfig, t: float, command: float, applied: float) -> None:
    faults = ActuatorFaults([fault], [1, 2])
    assert faults.applied(t, [0.7, command]) == pytest.approx([0.7, applied], rel=1e-15)


def test_a_fault_on_a_module_the_robot_lacks_is_named() -> None:
    with pytest.raises(ConfigError, match=r"faults\.0\.module"):
        ActuatorFaults([FaultConfig(module=3, kind="ramp", onset=0.0)], [1, 2])
