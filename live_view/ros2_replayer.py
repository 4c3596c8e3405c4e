"""``mrr replay --samples BAG``: a rosbag2 log's joint states and commands back onto rmw_zenoh's keys, as the robot's
own publishers put them (``ros2 bag play``, without ROS).

The robot file's ``ros2:`` block names the two topics; each recorded message goes, as its CDR bytes, to its
topic's rmw_zenoh key (:func:`mrr_contract.ros2_messages.topic_key`) with rmw_zenoh's attachment: a sequence
number per topic (1, 2, ...), the message's log time as its source timestamp, and its publisher's GID. While it
plays, it is a node of the ROS 2 graph, ``mrr_replay``, with a publisher per topic (their liveliness tokens and
GIDs as rmw_zenoh makes them: :mod:`mrr_contract.ros2_graph`). The source
timestamp being the log time, ``mrr agent --source ros2`` pairs the states with their commands by the very
times the offline reader does (:mod:`mrr_contract.ros2_bags`), and so gives the residuals ``mrr detect`` gives on
the bag. Messages are paced by their log time (``speed`` 0: as fast as possible).
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import zenoh

from mrr_contract.config import RobotConfig
from mrr_contract.errors import ConfigError, LogFormatError
from mrr_contract.ros2_graph import Ros2Node, gid_of
from mrr_contract.ros2_messages import COMMAND_ARRAY, JOINT_STATE, MessageType, topic_key, write_attachment
from mrr_contract.runtime import service_logger, stop_on_signals
from mrr_contract.zenoh_session import open_session

__all__ = ["run_rosbag_replay"]

# the longest single sleep, so that a stop is seen quickly [s]
_NAP = 0.05
_NODE_NAME = "mrr_replay"


def run_rosbag_replay(
    path: str | Path,
    robot: RobotConfig,
    zenoh_conf: zenoh.Config,
    speed: float = 1.0,
    stop: threading.Event | None = None,
) -> int:
    """Replay the bag at ``path`` (its folder) for ``robot``'s ``ros2:`` mapping; the exit status.

    Raises:
        ConfigError: no ``ros2:`` block, or ``rosbags`` missing.
        LogFormatError: a mapped topic missing from the bag, or of another type.
    """
    mapping = robot.ros2
    if mapping is None:
        raise ConfigError(robot.source, [("ros2", "replaying a rosbag2 log needs the robot file's ros2: block")])
    try:
        from rosbags.highlevel import AnyReader  # noqa: PLC0415 - the ros2 extra, loaded for a bag only
    except ImportError as exc:
        raise ConfigError("rosbag2", [("", f"pip install 'mrr-fdi[ros2]' ({exc})")]) from None
    log = service_logger("replay")
    stop = stop or stop_on_signals()
    kinds: dict[str, MessageType] = {
        mapping.joint_states: JOINT_STATE,
        mapping.commands.topic: COMMAND_ARRAY if mapping.commands.type == "Float64MultiArray" else JOINT_STATE,
    }
    with AnyReader([Path(path)]) as reader:
        have = {c.topic: c.msgtype for c in reader.connections}
        problems = [f"no {t} ({k.name})" for t, k in kinds.items() if t not in have]
        problems += [f"{t} is {have[t]}, not {k.name}" for t, k in kinds.items() if t in have and have[t] != k.name]
        if problems:
            raise LogFormatError(str(path), None, "; ".join(problems))
        connections = [c for c in reader.connections if c.topic in kinds]
        with open_session(zenoh_conf, what="mrr replay") as session:
            keys = {t: topic_key(t, k, mapping.domain_id) for t, k in kinds.items()}
            pubs = {
                t: session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
                for t, key in keys.items()
            }
            node = Ros2Node(mapping.domain_id, str(session.info.zid()), _NODE_NAME)
            tokens = {t: node.publisher_token(k, t, kinds[t]) for k, t in enumerate(kinds, start=1)}
            gids = {t: gid_of(token) for t, token in tokens.items()}
            graph = [session.liveliness().declare_token(tok) for tok in (node.token, *tokens.values())]
            seqs = dict.fromkeys(kinds, 0)
            start = time.monotonic()
            first: int | None = None
            behind = 0.0
            for conn, logged, raw in reader.messages(connections=connections):
                if stop.is_set():
                    break
                first = logged if first is None else first
                if speed > 0:
                    due = start + (logged - first) * 1e-9 / speed
                    while (wait := due - time.monotonic()) > 0 and not stop.is_set():
                        time.sleep(min(wait, _NAP))
                    behind = max(behind, time.monotonic() - due)
                seqs[conn.topic] += 1
                pubs[conn.topic].put(
                    bytes(raw), attachment=write_attachment(seqs[conn.topic], logged, gids[conn.topic])
                )
            for pub in pubs.values():
                pub.undeclare()
            for token in graph:
                token.undeclare()
    counts = ", ".join(f"{t} {n}" for t, n in seqs.items())
    took = time.monotonic() - start
    print(
        f"mrr replay: {sum(seqs.values())} messages of {path} on rmw_zenoh's keys ({counts}) in {took:.2f} s; "
        f"at most {1000 * behind:.1f} ms behind schedule",
        file=sys.stderr,
    )
    log.info("replayed %s", path)
    return 0
