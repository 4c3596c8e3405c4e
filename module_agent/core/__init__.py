"""Pure numerical core of a module's fault detector (imports only numpy).

Paper equation numbers are cited in each function's docstring; see
:mod:`module_agent.core.detector` for the per-sample algorithm, :mod:`module_agent.core.batch`
for the vectorized form, :mod:`module_agent.core.protocol` for what every detector offers and
:mod:`module_agent.core.threshold` for the thresholds of eq (31) and (53). The friction model
itself, eq (4)-(6), is :mod:`mrr_contract.friction`, shared with the simulated plant.
"""

from .acceleration import AccelerationDetector, acceleration_residuals
from .batch import BatchFaultDetector
from .calibration import ModuleCalibration, calibrate_residual
from .detector import FaultDetector
from .diagnosis import (
    DIAGNOSED_KINDS,
    FLAG_GAP,
    LOOK_BACK,
    Diagnosis,
    diagnose,
    diagnose_flag,
    friction_nuisance,
    longest_flag_episode,
    settle_time,
    warm_up_note,
)
from .filters import foh_coefficients, foh_coefficients_array
from .friction import regressor
from .params import DetectorParams, ModuleModel
from .protocol import Detector
from .threshold import Threshold, ThresholdMode

__all__ = [
    "AccelerationDetector",
    "BatchFaultDetector",
    "DIAGNOSED_KINDS",
    "Detector",
    "DetectorParams",
    "Diagnosis",
    "FLAG_GAP",
    "FaultDetector",
    "LOOK_BACK",
    "ModuleCalibration",
    "ModuleModel",
    "Threshold",
    "ThresholdMode",
    "acceleration_residuals",
    "calibrate_residual",
    "diagnose",
    "diagnose_flag",
    "foh_coefficients",
    "foh_coefficients_array",
    "friction_nuisance",
    "longest_flag_episode",
    "regressor",
    "settle_time",
    "warm_up_note",
]
