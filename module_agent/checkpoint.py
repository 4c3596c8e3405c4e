"""An agent's checkpoint: its detector's adapted state and its latch, so a restart resumes monitoring.

Written atomically (complete file or none) by the agent every ``--checkpoint-period`` and at a
clean exit; read at start. A checkpoint of another module, robot or configuration, or one older
than the allowed age, is refused with a message saying which.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from mrr_contract.checkpoint import CHECKPOINT_VERSION as VERSION
from mrr_contract.checkpoint import AgentCheckpoint
from mrr_contract.config import validation_problems
from mrr_contract.errors import ConfigError
from mrr_contract.logs import atomic_write_text

from .monitor import REJECT_KINDS, ModuleMonitor

__all__ = ["config_digest", "load_checkpoint", "save_checkpoint"]


def config_digest(module_config: dict[str, Any], detector_settings: dict[str, Any]) -> str:
    """SHA-256 of the module's configuration and detector settings (what the state depends on)."""
    text = json.dumps({"module": module_config, "detector": detector_settings}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def save_checkpoint(path: str | Path, monitor: ModuleMonitor, robot: str, digest: str, stamp: float) -> None:
    """Write the checkpoint of ``monitor`` (``stamp``: wall clock [s])."""
    monitor.sync()  # the state as the compiled lane holds it
    body = {
        "version": VERSION,
        "module": monitor.module,
        "robot": robot,
        "config_sha256": digest,
        "saved": stamp,
        "detector": monitor.detector.snapshot(),
        "monitor": {
            "samples": monitor.samples,
            "missed": monitor.missed,
            "last_seq": monitor.last_seq,
            "last_t": monitor.last_t,
            "fault_latched": monitor.fault_latched,
            "detection_time": monitor.detection_time,
            "rejected": monitor.rejected,
            "last_flag_t": monitor.last_flag_t,
            "longest_flag": monitor.longest_flag,
            "diagnosis": monitor.diagnosis.model_dump() if monitor.diagnosis is not None else None,
        },
    }
    atomic_write_text(path, json.dumps(body))


def load_checkpoint(
    path: str | Path, monitor: ModuleMonitor, robot: str, digest: str, now: float, max_age: float
) -> bool:
    """Resume ``monitor`` from ``path`` if it exists; ``False`` when there is none.

    Raises:
        ConfigError: the checkpoint is unreadable, of another module, robot or configuration, or older
            than ``max_age`` seconds; ``monitor`` is left as it was.
    """
    p = Path(path)
    if not p.exists():
        return False
    try:
        body = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ConfigError(str(p), [("", f"unreadable checkpoint: {exc}")]) from exc
    if not isinstance(body, dict) or body.get("version") != VERSION:
        raise ConfigError(str(p), [("version", f"not a version {VERSION} agent checkpoint")])
    try:
        ckpt = AgentCheckpoint.model_validate(body)
    except ValidationError as exc:
        raise ConfigError(str(p), validation_problems(exc)) from exc
    problems = []
    if ckpt.module != monitor.module:
        problems.append(("module", f"is module {ckpt.module}'s, this agent serves module {monitor.module}"))
    if ckpt.robot != robot:
        problems.append(("robot", f"is robot {ckpt.robot!r}'s, this agent's is {robot!r}"))
    if ckpt.config_sha256 != digest:
        problems.append(("config_sha256", "was saved with another module configuration or detector settings"))
    age = now - ckpt.saved
    if not age <= max_age:
        problems.append(("saved", f"is {age:.0f} s old, more than --checkpoint-max-age {max_age:g} s"))
    if problems:
        problems.append(("", "delete it (the detector then converges afresh) or start the agent that matches"))
        raise ConfigError(str(p), problems)
    mon = ckpt.monitor
    monitor.sync()  # what the compiled lane holds goes back first: the checkpoint's state replaces it
    try:
        # a state that does not fit changes nothing (the Detector protocol's restore), and it comes first
        monitor.detector.restore(dict(ckpt.detector))
    except (KeyError, ValueError, TypeError) as exc:
        raise ConfigError(str(p), [("detector", str(exc))]) from exc
    # from here on nothing can fail: every field is checked
    monitor.samples = mon.samples
    monitor.missed = mon.missed
    monitor.last_seq = mon.last_seq
    monitor.last_t = mon.last_t
    monitor.restore_latch(mon.fault_latched, mon.detection_time, mon.last_flag_t, mon.longest_flag, mon.diagnosis)
    for kind in REJECT_KINDS:
        monitor.rejected[kind] = mon.rejected.get(kind, 0)
    return True
