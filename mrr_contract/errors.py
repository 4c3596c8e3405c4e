"""The project's one exception hierarchy.

This module imports nothing outside the standard library, so the pure numerical
core (``module_agent.core``) can raise these errors without pulling in pydantic,
msgpack or zenoh.
"""

from __future__ import annotations

__all__ = [
    "CalibrationError",
    "ConfigError",
    "DetectorStateError",
    "LogFormatError",
    "MrrError",
    "NoAnswerError",
    "NonFiniteSampleError",
    "PlantDivergedError",
    "RejectedSampleError",
    "SampleError",
    "SampleOrderError",
    "SampleRangeError",
    "StudyError",
]


class MrrError(Exception):
    """Root of every error this project raises on purpose."""


class ConfigError(MrrError, ValueError):
    """A configuration file or value is invalid.

    Attributes:
        source: the file (or other origin) the value came from.
        problems: one ``(field, message)`` pair per invalid field; ``field`` is a
            dotted path such as ``modules.1.rho_c``.
    """

    def __init__(self, source: str, problems: list[tuple[str, str]]) -> None:
        self.source = source
        self.problems = list(problems)
        lines = [f"{source}: invalid configuration"]
        lines += [f"  {field or '<top level>'}: {message}" for field, message in self.problems]
        super().__init__("\n".join(lines))


class LogFormatError(MrrError, ValueError):
    """A sample or residual log is malformed.

    Attributes:
        path: the log file.
        line: 1-based line number in the file, or ``None`` for a file-level problem.
        reason: what is wrong there.
    """

    def __init__(self, path: str, line: int | None, reason: str) -> None:
        self.path = path
        self.line = line
        self.reason = reason
        where = f"{path}:{line}" if line is not None else path
        super().__init__(f"{where}: {reason}")


class SampleError(MrrError, ValueError):
    """A sample cannot be used by a detector; the detector state is unchanged."""


class NonFiniteSampleError(SampleError):
    """A sample holds NaN or an infinity."""


class SampleRangeError(SampleError):
    """A sample value is finite but beyond the detector's accepted magnitude."""


class SampleOrderError(SampleError):
    """A sample's timestamp is not after the previous one (duplicate or out of order)."""


class DetectorStateError(SampleError):
    """A sample, finite and in range, would still make the detector's state non-finite."""


class RejectedSampleError(SampleError):
    """A detector refused sample ``index`` of module ``module`` while replaying a log.

    Picklable across worker processes (the attributes are the exception's args).
    """

    def __init__(self, index: int, module: int, reason: str) -> None:
        super().__init__(index, module, reason)
        self.index = index
        self.module = module
        self.reason = reason

    def __str__(self) -> str:
        return f"module {self.module}, sample {self.index}: {self.reason}"


class CalibrationError(MrrError, ValueError):
    """Fault-free data that cannot give a threshold (too short, residual identically zero, ...)."""


class NoAnswerError(MrrError):
    """A query that no service answered (with a valid reply) within its timeout."""


class PlantDivergedError(MrrError):
    """The simulated plant's state became non-finite: a scenario drove it beyond its model's range."""


class StudyError(MrrError, ValueError):
    """An evaluation study that cannot run as configured, or an output folder holding another study."""
