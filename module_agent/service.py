"""``mrr agent --module ID``: one process per joint module, on Zenoh.

Opens one session; subscribes to its own module's samples only; runs the detector
(:class:`~module_agent.monitor.ModuleMonitor`); publishes the residual of every accepted
sample and the health on change and as a heartbeat (with the latched fault's diagnosis, made
on a thread of its own once due); declares its liveliness token;
answers ``status`` and ``reset`` queries. A bad message is counted and reported, never
fatal. SIGINT or SIGTERM ends it cleanly (the session is closed).
"""

from __future__ import annotations

import contextlib
import threading
import time
from typing import Any

import zenoh

from mrr_contract.config import DetectorConfig, RobotConfig
from mrr_contract.runtime import guarded, service_logger, stop_on_signals
from mrr_contract.wire import AgentStatus, Keys, Level, encode
from mrr_contract.zenoh_session import msgpack_encoding, open_session, reply_error

from .checkpoint import config_digest, load_checkpoint, save_checkpoint
from .factory import build_detector
from .monitor import DiagnosisJob, ModuleMonitor

__all__ = ["run_agent"]


def run_agent(
    module_id: int,
    robot: RobotConfig,
    detector: DetectorConfig,
    zenoh_conf: zenoh.Config,
    prefix: str = "mrr",
    heartbeat: float = 0.25,
    stale_timeout: float = 1.0,
    stop: threading.Event | None = None,
    checkpoint: str | None = None,
    checkpoint_period: float = 1.0,
    checkpoint_max_age: float = 300.0,
) -> int:
    """Serve one module until ``stop`` (default: SIGINT/SIGTERM) is set; returns the exit status.

    With ``checkpoint``, resume from that file if it exists (refused when stale or mismatched) and
    write it every ``checkpoint_period`` seconds and at a clean exit.
    """
    log = service_logger(f"agent.{module_id}")
    keys = Keys(robot.name, prefix)
    monitor = ModuleMonitor(module_id, build_detector(robot, detector, module_id), stale_timeout=stale_timeout)
    module_cfg = robot.module(module_id)
    settings = detector.settings_for(module_id)
    digest = config_digest(module_cfg.model_dump(), settings.model_dump())
    if checkpoint is not None and load_checkpoint(
        checkpoint, monitor, robot.name, digest, time.time(), checkpoint_max_age
    ):
        log.info("resumed from %s (%d samples, state %s)", checkpoint, monitor.samples, monitor.state)
    stop = stop or stop_on_signals()
    lock = threading.Lock()
    last: list[Any] = [None]
    msgpack = msgpack_encoding()

    with open_session(zenoh_conf, what=f"mrr agent {module_id}") as session:
        residuals = session.declare_publisher(keys.residual(module_id), encoding=msgpack)
        healths = session.declare_publisher(keys.health(module_id), encoding=msgpack)

        def publish_health(now: float) -> None:
            h = monitor.health(now, time.time())
            healths.put(encode(h))
            last[0] = (h.state, h.fault_latched, h.level == Level.STALE)

        @guarded(log, "a sample")
        def on_sample(sample: zenoh.Sample) -> None:
            now = time.monotonic()
            with lock:
                res = monitor.on_payload(sample.payload.to_bytes(), now)
                if res is not None:
                    residuals.put(res)
                # a health report on every change of state; WARN (rejected samples) waits for the
                # heartbeat, so it lasts one report period and mixed input cannot flood the bus
                if (monitor.state, monitor.fault_latched, monitor.level(now) == Level.STALE) != last[0]:
                    publish_health(now)

        @guarded(log, "a status query", on_error=reply_error)
        def on_status(query: zenoh.Query) -> None:
            with lock:
                now = time.monotonic()
                status = AgentStatus(
                    module=module_id,
                    robot=robot.name,
                    module_config=module_cfg,
                    detector_settings=settings,
                    health=monitor.health(now, time.time()),
                    theta_hat=list(monitor.detector.theta_hat),
                    t_elapsed=monitor.detector.t_elapsed,
                )
            query.reply(keys.status(module_id), encode(status), encoding=msgpack)

        @guarded(log, "a reset query", on_error=reply_error)
        def on_reset(query: zenoh.Query) -> None:
            with lock:
                was_latched = monitor.fault_latched
                monitor.reset()
                now = time.monotonic()
                publish_health(now)
                h = monitor.health(now, time.time())
            if was_latched:
                log.info("latched fault reset")
            query.reply(keys.reset(module_id), encode(h), encoding=msgpack)

        subscriber = session.declare_subscriber(keys.sample(module_id), on_sample)
        status_q = session.declare_queryable(keys.status(module_id), on_status)
        reset_q = session.declare_queryable(keys.reset(module_id), on_reset)
        # announced last: present means ready to take samples
        token = session.liveliness().declare_token(keys.agent(module_id))
        log.info("serving %s", keys.sample(module_id))
        with lock:
            publish_health(time.monotonic())
        next_save = time.monotonic() + checkpoint_period
        diagnosing: list[threading.Thread] = []

        @guarded(log, "a diagnosis")
        def diagnose(job: DiagnosisJob) -> None:
            result = job.run()  # without the lock: the samples go on meanwhile
            with lock:
                if monitor.apply_diagnosis(job, result):
                    publish_health(time.monotonic())
                    log.info("diagnosis: %s", monitor.health(time.monotonic(), time.time()).message)

        while not stop.wait(heartbeat):
            with lock:
                idle = not diagnosing or not diagnosing[-1].is_alive()
                job = monitor.diagnosis_job() if idle else None
            if job is not None:
                # on a thread of its own: a diagnosis takes 0.1-0.3 s of CPU, more on a busy machine, and neither
                # the samples nor this heartbeat may wait for it
                diagnosing[:] = [threading.Thread(target=diagnose, args=(job,), name="diagnosis", daemon=True)]
                diagnosing[0].start()
            with lock:
                publish_health(time.monotonic())
                monitor.reported()
                if checkpoint is not None and time.monotonic() >= next_save:
                    next_save += checkpoint_period
                    try:
                        save_checkpoint(checkpoint, monitor, robot.name, digest, time.time())
                    except OSError as exc:
                        log.warning("checkpoint not written: %s", exc)
        for thread in diagnosing:
            thread.join(timeout=5.0)  # before the session closes: it may still publish
        if checkpoint is not None:
            with lock, contextlib.suppress(OSError):
                save_checkpoint(checkpoint, monitor, robot.name, digest, time.time())
        reset_q.undeclare()
        status_q.undeclare()
        subscriber.undeclare()
        token.undeclare()
    return 0
