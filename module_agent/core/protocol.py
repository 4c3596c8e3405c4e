"""What every detector offers: the interface the agent, the log replay and the offline tools depend on.

A detector runs for one module, fed only that module's own samples, one at a time. The paper's
scheme (:class:`~module_agent.core.detector.FaultDetector`) is one; a baseline is another class
with the same members, and nothing above the core changes for it.
"""

from __future__ import annotations

from typing import Protocol

from .params import DetectorParams, ModuleModel
from .threshold import Threshold

__all__ = ["Detector"]


class Detector(Protocol):
    """One module's fault detector, stepped sample by sample.

    Its members hold what the last :meth:`step` found (torques rotor side [Nm]).
    """

    #: its settings: the filter's alpha and beta among them, which the diagnosis of a flag needs
    params: DetectorParams
    #: what it knows of its module's actuator (the diagnosis's nuisance reads its friction model)
    model: ModuleModel

    @property
    def e(self) -> float:
        """The residual compared with the threshold [Nm]."""
        ...

    @property
    def threshold(self) -> float:
        """``rho`` of the last sample [Nm]."""
        ...

    @property
    def bound(self) -> float:
        """The part of ``threshold`` the detector computes from its own signals, eq (30) [Nm]; 0 for most."""
        ...

    @property
    def fault(self) -> bool:
        """The last sample's flag."""
        ...

    @property
    def tau_f(self) -> float:
        """Filtered torque command [Nm]."""
        ...

    @property
    def tau_f_hat(self) -> float:
        """Filtered torque estimate [Nm]."""
        ...

    @property
    def theta_hat(self) -> tuple[float, ...]:
        """The adapted friction estimate, or ``()``."""
        ...

    @property
    def t_elapsed(self) -> float:
        """Time since the first sample [s]."""
        ...

    @property
    def n_samples(self) -> int:
        """Samples accepted so far."""
        ...

    @property
    def thresholds(self) -> Threshold:
        """The threshold rule in force."""
        ...

    @property
    def converging(self) -> bool:
        """True while the dead zone still tracks ``|e|`` (before ``t_c``)."""
        ...

    def step(self, t: float, qd: float, tau_s: float, tau_cmd: float) -> bool:
        """Take one sample; return the fault flag.

        Args:
            t: sample time [s], increasing.
            qd: joint velocity [rad/s].
            tau_s: joint torque sensor, link side [Nm].
            tau_cmd: motor torque command, rotor side [Nm].

        Raises:
            SampleError: the sample is refused (non-finite, out of range, out of order, or it would
                make the state non-finite); the detector's state is then unchanged.
        """
        ...

    def reset(self) -> None:
        """Forget all samples."""
        ...

    def snapshot(self) -> dict[str, object]:
        """Everything that evolves with the samples, JSON-safe (for checkpoints)."""
        ...

    def restore(self, state: dict[str, object]) -> None:
        """Continue from a :meth:`snapshot`; raises ``ValueError`` and changes nothing if it does not fit."""
        ...
