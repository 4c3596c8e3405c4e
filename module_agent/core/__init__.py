"""Pure numerical core of a module's fault detector (imports only numpy).

Paper equation numbers are cited in each function's docstring; see
:mod:`module_agent.core.detector` for the per-sample algorithm and
:mod:`module_agent.core.batch` for the vectorized form.
"""

from .batch import BatchFaultDetector
from .calibration import ModuleCalibration, calibrate_residual
from .detector import FaultDetector
from .filters import foh_coefficients, foh_coefficients_array
from .friction import friction_torque, load_factor, regressor, sat
from .params import DetectorParams, ModuleModel, ThresholdMode

__all__ = [
    "BatchFaultDetector",
    "DetectorParams",
    "FaultDetector",
    "ModuleCalibration",
    "ModuleModel",
    "ThresholdMode",
    "calibrate_residual",
    "foh_coefficients",
    "foh_coefficients_array",
    "friction_torque",
    "load_factor",
    "regressor",
    "sat",
]
