"""A module agent's logic, without the transport: decode, validate, detect, latch, diagnose, report health.

The service (:mod:`module_agent.service`) feeds :class:`ModuleMonitor` payloads and the clock; nothing here reads
a clock or touches Zenoh, so tests drive it directly. The monitor is its parts, one job each:

- :mod:`.intake`: the samples' order and counts, what was refused and why, what went missing, how late;
- :mod:`.latch`: the latched fault and its flag episodes;
- :mod:`.diagnosis_schedule`: the samples kept for a diagnosis, when a look is due, its result;
- :mod:`.thinning`: which residuals go out (``--residual-every``);
- :mod:`.batching`: every residual, N to a message (``--residual-batch``);
- :mod:`.health`: the level and the message, from the parts;
- :mod:`.lane`: the compiled lane, which does all of it at once for the usual sample (numba), its fields in one
  record while it does;
- :mod:`.module_monitor`: the order a sample goes through them.

The detector's state is ``converging`` (before ``t_c``), ``monitoring`` or ``fault``. A flagged fault stays
latched, with its detection time, until :meth:`ModuleMonitor.reset`; the latch never depends on the diagnosis.
"""

from __future__ import annotations

from .batching import ResidualBatch
from .diagnosis_schedule import END_WATCH, FIRST_FIT_SPAN, RING, DiagnosisJob, DiagnosisSchedule, diagnosis_message
from .health import health_report, level_of
from .intake import LAG_WARN, MISSED_WARN, REJECT_KINDS, SampleIntake
from .lane import LANE_MISSES, LANE_PAUSE, CompiledLane
from .latch import FLAG_GAP, FaultLatch
from .module_monitor import ModuleMonitor
from .thinning import ResidualThinning

__all__ = [
    "CompiledLane",
    "DiagnosisJob",
    "DiagnosisSchedule",
    "END_WATCH",
    "FIRST_FIT_SPAN",
    "FLAG_GAP",
    "FaultLatch",
    "LAG_WARN",
    "LANE_MISSES",
    "LANE_PAUSE",
    "MISSED_WARN",
    "ModuleMonitor",
    "REJECT_KINDS",
    "RING",
    "ResidualBatch",
    "ResidualThinning",
    "SampleIntake",
    "diagnosis_message",
    "health_report",
    "level_of",
]
