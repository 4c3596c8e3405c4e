"""``mrr agent --module ID``: a joint module's agent on Zenoh; ``--module 1-32``: many in one process.

Opens one session; each module's agent takes its own module's samples only; runs the detector
(:class:`~module_agent.monitor.ModuleMonitor`); publishes the residual of every accepted
sample (or one per ``--residual-every`` N) and the health on change and as a heartbeat (with the
latched fault's diagnosis, made on a thread of its own once due); declares its liveliness token;
answers ``status`` and ``reset`` queries. A bad message is counted and reported, never
fatal. SIGINT or SIGTERM ends it cleanly (the session is closed). A host of several modules runs one
such agent per module on its one session: on the wire nothing tells them from agents of their own
process (docs/deployment.md says when to run which); from a quarter of the robot's modules on it takes
their samples on one subscription and hands each to its module's agent.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, Literal

import zenoh

from mrr_contract.config import DetectorConfig, RobotConfig
from mrr_contract.runtime import guarded, service_logger, stop_on_signals
from mrr_contract.wire import AgentStatus, Keys, Level, encode
from mrr_contract.zenoh_session import msgpack_encoding, open_session, reply_error

from . import compiled
from .checkpoint import config_digest, load_checkpoint, save_checkpoint
from .core import Diagnosis
from .diagnosis_queue import DiagnosisQueue
from .factory import build_detector
from .monitor import DiagnosisJob, ModuleMonitor
from .ros2_feed import Ros2Feed

__all__ = ["CHECKPOINT_FIELD", "checkpoint_path", "one_subscription", "run_agent"]

# what a host's --checkpoint names once per module: agent{module}.ckpt.json
CHECKPOINT_FIELD = "{module}"


def checkpoint_path(template: str, module_id: int, hosted: int) -> str:
    """Module ``module_id``'s checkpoint file: ``template`` with ``{module}`` put in (as it is for one module).

    Raises:
        ValueError: ``hosted`` modules would share one file (no ``{module}`` in ``template``).
    """
    if CHECKPOINT_FIELD not in template:
        if hosted > 1:
            raise ValueError(f"{template!r}: {hosted} modules would share one file; put {CHECKPOINT_FIELD} in its name")
        return template
    return template.replace(CHECKPOINT_FIELD, str(module_id))


class _Agent:
    """One module's agent on a session it may share with others (``mrr agent --module 1-32``).

    On the wire it is what a process of its own would be: its keys, liveliness token, status and reset,
    checkpoint, latch and diagnosis thread. Its callbacks take its own lock only, so an error or a slow
    moment in one module's handling never reaches another's.
    """

    def __init__(
        self,
        module_id: int,
        robot: RobotConfig,
        detector: DetectorConfig,
        keys: Keys,
        stale_timeout: float,
        checkpoint: str | None,
        checkpoint_period: float,
        checkpoint_max_age: float,
        residual_every: int = 1,
        diagnoses: DiagnosisQueue | None = None,
        residual_batch: int = 1,
    ) -> None:
        self.module_id = module_id
        self.robot = robot
        self.keys = keys
        self.log = service_logger(f"agent.{module_id}")
        self.monitor = ModuleMonitor(
            module_id,
            build_detector(robot, detector, module_id),
            stale_timeout=stale_timeout,
            residual_every=residual_every,
            residual_batch=residual_batch,
        )
        self.module_cfg = robot.module(module_id)
        self.settings = detector.settings_for(module_id)
        self.digest = config_digest(self.module_cfg.model_dump(), self.settings.model_dump())
        self.checkpoint = checkpoint
        self.checkpoint_period = checkpoint_period
        if checkpoint is not None and load_checkpoint(
            checkpoint, self.monitor, robot.name, self.digest, time.time(), checkpoint_max_age
        ):
            self.log.info(
                "resumed from %s (%d samples, state %s)", checkpoint, self.monitor.samples, self.monitor.state
            )
        self.lock = threading.Lock()
        # the hot path (1 kHz a module): its own guard, one Python frame fewer than guarded's (a host of 64 runs it
        # 64 000 times a second); an error is what guarded would say of it
        self._sample_error = guarded(self.log, "a sample")(_raise)
        self._last: Any = None
        # where its diagnoses run: its process's one queue (shared by a host's agents), else a queue of its own
        self.diagnoses = diagnoses or DiagnosisQueue(1, "thread", self.log)
        self._own_queue = diagnoses is None
        self._declared: list[Any] = []
        self._next_save = time.monotonic() + checkpoint_period

    # ------------------------------------------------------------ on the session
    def start(self, session: zenoh.Session, subscribe: bool = True, ready: Callable[[], None] | None = None) -> None:
        """Declare its publishers, subscriber (unless its host subscribes for all: then ``ready`` is called once
        it can take samples), queryables and (last: present means ready) its token."""
        msgpack = msgpack_encoding()
        keys, m = self.keys, self.module_id
        # every residual N at a time on ``residuals`` (--residual-batch), else each (or the thinned) on ``residual``
        key = keys.residuals(m) if self.monitor.residual_batch > 1 else keys.residual(m)
        self._residuals = session.declare_publisher(key, encoding=msgpack)
        self._healths = session.declare_publisher(keys.health(m), encoding=msgpack)
        self._msgpack = msgpack
        own = [session.declare_subscriber(keys.sample(m), self.on_sample)] if subscribe else []
        self._declared = [
            *own,
            session.declare_queryable(
                keys.status(m), guarded(self.log, "a status query", on_error=reply_error)(self._on_status)
            ),
            session.declare_queryable(
                keys.reset(m), guarded(self.log, "a reset query", on_error=reply_error)(self._on_reset)
            ),
        ]
        if ready is not None:
            ready()
        self._declared.append(session.liveliness().declare_token(keys.agent(m)))
        self.log.info("serving %s", keys.sample(m))
        with self.lock:
            self._publish_health(time.monotonic())

    def _publish_health(self, now: float) -> None:
        h = self.monitor.health(now, time.time())
        self._healths.put(encode(h))
        self._last = (h.state, h.fault_latched, h.level == Level.STALE)

    def on_sample(self, sample: zenoh.Sample) -> None:
        """A sample from Zenoh; an error in it is logged, never raised (:func:`~mrr_contract.runtime.guarded`)."""
        try:
            # how long after its publisher stamped it (Zenoh's timestamp, when it has one) the sample is handled:
            # the transport and the queue of samples before it (across two computers their clocks must agree: NTP)
            stamp = sample.timestamp
            self.take(sample.payload.to_bytes(), stamp.get_time_as_ntp64().as_secs_f64() if stamp is not None else None)
        except Exception as exc:
            self._sample_error(exc)

    def take(self, payload: bytes, stamped: float | None) -> None:
        """One sample's payload (``SampleMsg``), stamped by its publisher at ``stamped`` [s since epoch]."""
        now = time.monotonic()
        monitor = self.monitor
        with self.lock:
            lag = time.time() - stamped if stamped is not None else None
            intake = monitor.intake
            before = intake.samples
            res = monitor.on_payload(payload, now, lag)
            if res is not None:
                self._residuals.put(res)
            # a health report on every change of state an accepted sample makes, and on the first sample after a
            # STALE report; WARN (rejected samples) waits for the heartbeat, so it lasts one report period and
            # mixed input cannot flood the bus. The state is looked at only when the monitor says it may have
            # changed (ModuleMonitor.news): a lane's usual sample leaves it as it was
            last = self._last
            if intake.samples != before and (monitor.news or last is None or last[2]):
                monitor.news = False
                if not monitor.unchanged(last):
                    self._publish_health(now)

    def source_rejected(self, kind: str, count: int, detail: str) -> None:
        """Samples its source could not make, counted in its health (:meth:`ModuleMonitor.source_rejected`)."""
        with self.lock:
            self.monitor.source_rejected(kind, count, detail)

    def _on_status(self, query: zenoh.Query) -> None:
        with self.lock:
            self.monitor.sync()  # the detector's estimate as the compiled lane holds it
            now = time.monotonic()
            status = AgentStatus(
                module=self.module_id,
                robot=self.robot.name,
                module_config=self.module_cfg,
                detector_settings=self.settings,
                health=self.monitor.health(now, time.time()),
                theta_hat=list(self.monitor.detector.theta_hat),
                t_elapsed=self.monitor.detector.t_elapsed,
            )
        query.reply(self.keys.status(self.module_id), encode(status), encoding=self._msgpack)

    def _on_reset(self, query: zenoh.Query) -> None:
        with self.lock:
            was_latched = self.monitor.fault_latched
            self.monitor.reset()
            now = time.monotonic()
            self._publish_health(now)
            h = self.monitor.health(now, time.time())
        if was_latched:
            self.log.info("latched fault reset")
        query.reply(self.keys.reset(self.module_id), encode(h), encoding=self._msgpack)

    def _diagnosed(self, job: DiagnosisJob, result: Diagnosis | str) -> None:
        """A job's result, on the queue's worker (the samples went on meanwhile)."""
        with self.lock:
            if self.monitor.apply_diagnosis(job, result):
                self._publish_health(time.monotonic())
                self.log.info("diagnosis: %s", self.monitor.health(time.monotonic(), time.time()).message)

    # ------------------------------------------------------------ the heartbeat
    def beat(self) -> None:
        """The heartbeat: a due diagnosis started, the health published, the checkpoint written when due."""
        with self.lock:
            job = self.monitor.diagnosis_job()
            if job is not None:
                # to the process's queue: a diagnosis takes 0.1-0.3 s of CPU, more on a busy machine, and neither
                # the samples nor the heartbeat may wait for it, nor may many modules' fits at once crowd the
                # samples out (its result comes back on the queue's worker, which takes this lock then)
                asked = self.diagnoses.submit(self.module_id, job, self._diagnosed, first=job.first)
                ahead = self.diagnoses.ahead_of(self.module_id)
                self.monitor.diagnosis_wait = (
                    f"the queue of diagnoses is full ({self.diagnoses.limit}): asked again at the next look"
                    if asked == "shed"
                    else f"queued behind {ahead} other module(s)"
                    if ahead
                    else ""
                )
        with self.lock:
            # the residuals a batch holds go out with the heartbeat: a stream that stops leaves none unsent
            pending = self.monitor.flush_residuals()
            if pending is not None:
                self._residuals.put(pending)
            self._publish_health(time.monotonic())
            self.monitor.reported()
            if self.checkpoint is not None and time.monotonic() >= self._next_save:
                self._next_save += self.checkpoint_period
                try:
                    save_checkpoint(self.checkpoint, self.monitor, self.robot.name, self.digest, time.time())
                except OSError as exc:
                    self.log.warning("checkpoint not written: %s", exc)

    def close(self) -> None:
        """Wait for its diagnosis (it may still publish), write its checkpoint, undeclare all it declared.

        A host closes the queue its agents share before it closes them."""
        if self._own_queue:
            self.diagnoses.close()
        with self.lock:
            pending = self.monitor.flush_residuals()
            if pending is not None and self._declared:
                with contextlib.suppress(Exception):
                    self._residuals.put(pending)
        if self.checkpoint is not None:
            with self.lock, contextlib.suppress(OSError):
                save_checkpoint(self.checkpoint, self.monitor, self.robot.name, self.digest, time.time())
        for declared in reversed(self._declared):
            with contextlib.suppress(Exception):  # one module's undeclare failing leaves the others to go
                declared.undeclare()
        self._declared = []


def _raise(exc: Exception) -> None:
    raise exc


def run_agent(
    module_id: int | Sequence[int],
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
    residual_every: int = 1,
    source: Literal["mrr", "ros2"] = "mrr",
    residual_batch: int = 1,
) -> int:
    """Serve one module, or host several on one session, until ``stop`` (default: SIGINT/SIGTERM); the exit status.

    ``source``: where the samples come from: the modules' own ``SampleMsg`` keys (``mrr``), or a ROS 2 robot's
    JointState and command topics over rmw_zenoh, as the robot file's ``ros2:`` block maps them
    (:class:`~module_agent.ros2_feed.Ros2Feed`).

    Each hosted module is its own agent on the wire (:class:`_Agent`). With ``checkpoint``, each resumes from its
    file if it exists (refused when stale or mismatched) and writes it every ``checkpoint_period`` seconds and at a
    clean exit; a host's ``checkpoint`` names a file per module with ``{module}`` (:func:`checkpoint_path`).
    ``residual_every``: one residual published per that many samples; ``residual_batch``: every residual, that
    many to a message on ``module/<id>/residuals`` (:class:`ModuleMonitor`).

    A host of at least a quarter of the robot's modules subscribes once, to every module's samples, and hands
    each to its module's agent (:func:`one_subscription`).

    Raises:
        ValueError: no module, a module twice, or a host's modules sharing one checkpoint file.
    """
    ids = [module_id] if isinstance(module_id, int) else list(module_id)
    if not ids or len(set(ids)) != len(ids):
        raise ValueError(f"modules {ids}: give each module once, at least one")
    keys = Keys(robot.name, prefix)
    paths = {m: checkpoint_path(checkpoint, m, len(ids)) if checkpoint else None for m in ids}
    name = f"agent {ids[0]}" if len(ids) == 1 else f"agent host of modules {_ranges(ids)}"
    log = service_logger(f"agent.{ids[0]}" if len(ids) == 1 else "agent.host")
    # the process's diagnoses, one at a time, each module waiting at most once: a host's in a worker process of
    # their own (its fits beside the samples, not taking turns with them), one agent's on a thread
    diagnoses = DiagnosisQueue(len(ids), "process" if len(ids) > 1 else "thread", log, start=False)
    agents = [
        _Agent(
            m,
            robot,
            detector,
            keys,
            stale_timeout,
            paths[m],
            checkpoint_period,
            checkpoint_max_age,
            residual_every,
            diagnoses,
            residual_batch,
        )
        for m in ids
    ]
    stop = stop or stop_on_signals()
    shared = source == "mrr" and one_subscription(len(ids), len(robot.modules))
    # a host's one subscription: each sample to its module's agent once that one is ready, others dropped
    by_key: dict[str, Callable[[zenoh.Sample], None]] = {}
    # a ROS 2 robot's topics, paired into each module's samples: each to its agent once that one is ready
    by_module: dict[int, _Agent] = {}
    feed = None
    if source == "ros2":

        def take(module: int, payload: bytes, stamped: float | None) -> None:
            agent = by_module.get(module)
            if agent is not None:
                agent.take(payload, stamped)

        def reject(module: int, kind: str, n: int, detail: str) -> None:
            agent = by_module.get(module)
            if agent is not None:
                agent.source_rejected(kind, n, detail)

        feed = Ros2Feed(robot, ids, take, reject)

    def dispatch(sample: zenoh.Sample) -> None:
        on_sample = by_key.get(str(sample.key_expr))
        if on_sample is not None:
            on_sample(sample)  # guarded on its own: one module's error stays in its log

    if compiled.warm_up_lane():  # before the first sample: the first on a machine compiles it (~3 s)
        log.info("samples on the compiled lane (numba)")
    with open_session(zenoh_conf, what=f"mrr {name}") as session:
        started: list[_Agent] = []
        subscriber = session.declare_subscriber(keys.sample("*"), dispatch) if shared else None
        feeds = feed.declare(session) if feed is not None else []
        if feed is not None:
            log.info("samples from ROS 2: %s and %s (rmw_zenoh)", feed.state_key, feed.command_key)
        # each hosted module's sample key declared on the session: the module's other keys (its residual, health,
        # status, reset) made each of its samples dearer to deliver to the one subscription, 10.9 against 4.2 us
        # at 64 modules, and with its own key declared 3.6 us (bench_host_path.py, "A host's cost per sample")
        declared_keys: list[zenoh.KeyExpr] = []
        try:
            if shared:
                declared_keys = [session.declare_keyexpr(keys.sample(m)) for m in ids]
            for agent in agents:
                if feed is not None:
                    ready = functools.partial(by_module.__setitem__, agent.module_id, agent)
                else:
                    ready = functools.partial(by_key.__setitem__, keys.sample(agent.module_id), agent.on_sample)
                agent.start(session, subscribe=source == "mrr" and not shared, ready=ready if shared or feed else None)
                started.append(agent)
            if len(ids) > 1:
                how = (
                    "the robot's two ROS 2 topics"
                    if feed is not None
                    else "one subscription to every module's samples"
                    if shared
                    else "a subscription per module"
                )
                log.info("hosting %d modules (%s) on one session, %s", len(ids), _ranges(ids), how)
            # the modules' heartbeats spread over the period, one at a time: 64 in a row held the interpreter for
            # 5 ms (up to 18), and the samples waited
            diagnoses.start()  # its worker (a host's: a process) once the agents are up, before any flag
            beats = itertools.cycle(started)
            while not stop.wait(heartbeat / len(started)):
                if feed is not None:
                    guarded(log, "the ROS 2 feed's timeout")(feed.expire)()
                agent = next(beats)
                # one module's trouble (a full disk for its checkpoint, a bug) never stops the others' heartbeat
                guarded(agent.log, "the heartbeat")(agent.beat)()
        finally:
            for sub in [subscriber, *feeds]:
                if sub is not None:
                    with contextlib.suppress(Exception):
                        sub.undeclare()
            diagnoses.close()  # the running one's result published before its agent goes
            for agent in started:
                agent.close()
            for key in declared_keys:
                with contextlib.suppress(Exception):
                    session.undeclare(key)
    return 0


def one_subscription(hosted: int, modules: int) -> bool:
    """Whether a host of ``hosted`` of a robot's ``modules`` takes their samples on one subscription.

    A subscription per module has Zenoh's threads take turns at the interpreter: a process that only decodes
    64 modules' samples at 1 kHz took 113 % of a core so, against 27 % on one subscription to every module's
    samples (``module/*/sample``), 17.7 against 4.2 us a sample (``benchmarks/bench_host_path.py``). But one
    subscription also delivers, and drops, the samples of the modules the host does not serve: it pays from
    a quarter of the robot on (4.2 / 17.7).
    """
    return hosted > 1 and 4 * hosted >= modules


def _ranges(ids: Sequence[int]) -> str:
    """``[1, 2, 3, 5]`` -> ``1-3,5``."""
    out: list[str] = []
    for m in sorted(ids):
        if out and m == int(out[-1].rsplit("-", 1)[-1]) + 1:
            out[-1] = f"{out[-1].split('-')[0]}-{m}"
        else:
            out.append(str(m))
    return ",".join(out)
