"""``mrr ros2-diagnostics``: the supervisor's health as ROS 2 ``/diagnostics``, on rmw_zenoh's keys.

One Zenoh session. Every ``period`` (1 s, as ROS diagnostics usually go) it asks the supervisor's health
(:class:`mrr_contract.client.SupervisorClient`), turns it into a ``diagnostic_msgs/msg/DiagnosticArray``
(:func:`live_view.ros2_cdr.diagnostics_of`: one status for the robot, one per module) and puts its CDR on
rmw_zenoh's key of ``/diagnostics`` (``0/diagnostics/diagnostic_msgs::msg::dds_::DiagnosticArray_/RIHS01_...``)
with rmw_zenoh's attachment (sequence number, source timestamp, GID). It declares the liveliness tokens of a node
(``mrr_diagnostics``) and of its publisher, so that ``ros2 node list``, ``ros2 topic list`` and ``ros2 topic echo
/diagnostics`` over rmw_zenoh (``RMW_IMPLEMENTATION=rmw_zenoh_cpp``, ROS 2 Jazzy) find them, and so do
``diagnostic_aggregator`` and ``rqt_robot_monitor``. Formats and their sources in rmw_zenoh: :mod:`live_view.ros2_cdr`.

While the supervisor does not answer (or answers something that is no health), the robot is published STALE
with the reason, and so is every module of its last answer; the service never stops on it, nor on an error in
one period (logged, and the next period goes on).
"""

from __future__ import annotations

import threading
import time

import zenoh

from mrr_contract.client import SupervisorClient
from mrr_contract.runtime import service_logger, stop_on_signals
from mrr_contract.zenoh_session import open_session

from .polling import poll_supervisor_health
from .ros2_cdr import DEFAULT_NODE_NAME, TOPIC, DiagnosticArray, Ros2DiagnosticsState, Ros2Graph, to_cdr

__all__ = ["run_ros2_diagnostics"]


def run_ros2_diagnostics(
    robot: str,
    zenoh_conf: zenoh.Config,
    domain_id: int = 0,
    period: float = 1.0,
    prefix: str = "mrr",
    stop: threading.Event | None = None,
    health_timeout: float | None = None,
    node_name: str = DEFAULT_NODE_NAME,
) -> int:
    """Publish the robot's health on ROS 2 ``/diagnostics`` (rmw_zenoh) every ``period`` until ``stop``.

    Prints ``ros2-diagnostics: /diagnostics on KEY`` on stdout once the tokens are declared.

    Args:
        robot: the robot's name in the keys.
        zenoh_conf: the Zenoh session's configuration (the router the ROS 2 nodes use too).
        domain_id: ``ROS_DOMAIN_ID`` of the ROS 2 graph.
        period: how often the health is asked and published [s].
        stop: stops the loop (default: SIGINT or SIGTERM).
        health_timeout: how long each ask waits [s] (default ``min(0.8 period, 2)``).
        node_name: the ROS 2 node's name.

    Returns:
        The exit status, 0.

    Raises:
        ValueError: a bad ``domain_id``, ``node_name``, ``period`` or robot name (before any session is opened).
        RouterUnreachableError: no Zenoh router let the session in.
    """
    if not period > 0:
        raise ValueError(f"period {period!r}: must be > 0")
    state = Ros2DiagnosticsState(robot, prefix)
    Ros2Graph(domain_id, "0", node_name)  # checks the domain and the node name before the session opens
    log = service_logger("ros2")
    stop = stop or stop_on_signals()
    timeout = health_timeout if health_timeout is not None else min(0.8 * period, 2.0)
    with open_session(zenoh_conf, what="mrr ros2-diagnostics") as session:
        graph = Ros2Graph(domain_id, str(session.info.zid()), node_name)
        publisher = session.declare_publisher(
            graph.topic_key,
            encoding=zenoh.Encoding.APPLICATION_CDR,
            reliability=zenoh.Reliability.RELIABLE,
            congestion_control=zenoh.CongestionControl.DROP,
        )
        tokens = [session.liveliness().declare_token(k) for k in (graph.node_token, graph.publisher_token)]
        log.info("ROS 2 node /%s (domain %d): publisher of %s on %s", node_name, domain_id, TOPIC, graph.topic_key)
        print(f"ros2-diagnostics: {TOPIC} on {graph.topic_key}", flush=True)
        supervisor = SupervisorClient(session, robot=robot, prefix=prefix, timeout=timeout)
        published = 0

        def publish(array: DiagnosticArray) -> None:
            nonlocal published
            publisher.put(to_cdr(array), attachment=state.next_attachment(graph.gid, time.time_ns()))
            published += 1

        # an answer as it is; no answer (or a session error) as STALE, saying why
        poll_supervisor_health(
            supervisor,
            period,
            stop,
            lambda view: publish(state.of_answer(view)),
            lambda reason: publish(state.of_silence(reason, time.time())),
            log,
        )
        for token in tokens:
            token.undeclare()
        publisher.undeclare()
    log.info("stopped after %d messages on %s", published, TOPIC)
    return 0
