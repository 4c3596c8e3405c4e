"""The robot's keys as Foxglove and MCAP see them: one topic, one JSON schema, JSON messages.

What ``mrr foxglove`` serves, what ``mrr record`` writes and what ``mrr detect`` and ``mrr replay``
read back from an MCAP file. A put under ``<prefix>/<robot>/`` becomes a message on the topic of its
key relative to the robot, with a leading ``/``::

    mrr/paper_two_link/module/1/residual   ->  /module/1/residual   (ResidualMsg as JSON)
    mrr/paper_two_link/supervisor/event    ->  /supervisor/event    (EventMsg as JSON)

A batch of residuals (``module/<id>/residuals``, ``mrr agent --residual-batch``) becomes its residuals, each a
message on ``/module/<id>/residual`` as if it had come alone (:func:`translate_all`): a Foxglove plot or a
recording's reader sees every residual the same way whichever way the agent sent it.

Each topic carries one message class (:data:`TOPIC_MESSAGES`) with a self-contained JSON schema
(Foxglove's panels read ``jsonschema`` without ``$ref``). A payload that is not a valid message is
not lost: it goes to :data:`REJECTED_TOPIC` with its key, its bytes (base64) and the reason, so a
recording keeps what the bus carried and a replay can put it back.

Pure: no Zenoh, no file I/O.
"""

from __future__ import annotations

import base64
import copy
import re
from typing import Any

from pydantic import BaseModel

from .wire import (
    RESIDUAL_BATCH_COLUMNS,
    EventMsg,
    HealthMsg,
    Keys,
    ResidualBatchMsg,
    ResidualMsg,
    SampleMsg,
    SupervisorHealth,
    TopologyMsg,
    WireError,
    decode,
    decode_sample,
)

__all__ = [
    "MESSAGE_ENCODING",
    "REJECTED_SCHEMA",
    "REJECTED_TOPIC",
    "SCHEMA_ENCODING",
    "SUPERVISOR_HEALTH_TOPIC",
    "TOPIC_MESSAGES",
    "TopicMessage",
    "json_schema",
    "key_of_topic",
    "message_class",
    "rejected_payload",
    "schema_name",
    "schema_of_topic",
    "to_json",
    "topic_of",
    "translate",
    "translate_all",
]

MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
REJECTED_TOPIC = "/rejected"
# the supervisor's aggregated health is a query; the bridge and the recorder ask it and log the answer here
SUPERVISOR_HEALTH_TOPIC = "/supervisor/health"

# topic patterns (``*`` one id) and the message each carries
TOPIC_MESSAGES: dict[str, type[BaseModel]] = {
    "/module/*/sample": SampleMsg,
    "/module/*/residual": ResidualMsg,
    "/module/*/residuals": ResidualBatchMsg,
    "/module/*/health": HealthMsg,
    "/supervisor/event": EventMsg,
    SUPERVISOR_HEALTH_TOPIC: SupervisorHealth,
    "/sim/topology": TopologyMsg,
}

REJECTED_SCHEMA: dict[str, Any] = {
    "title": "mrr.Rejected",
    "description": "a payload on the robot's keys that was not a valid message, kept as it came",
    "type": "object",
    "properties": {
        "key": {"type": "string", "description": "the Zenoh key it was put on"},
        "reason": {"type": "string", "description": "why it is not a message (WireError kind and detail)"},
        "payload_base64": {"type": "string", "description": "the payload's bytes, base64"},
    },
    "required": ["key", "reason", "payload_base64"],
}

_PATTERNS = [(re.compile("^" + re.escape(p).replace(r"\*", r"[0-9]+") + "$"), cls) for p, cls in TOPIC_MESSAGES.items()]

TopicMessage = tuple[str, dict[str, Any]]


def topic_of(keys: Keys, key: str) -> str | None:
    """The topic of ``key`` (``/`` and the key relative to the robot), ``None`` for a key of another robot."""
    if not key.startswith(keys.base + "/"):
        return None
    return key[len(keys.base) :]


def key_of_topic(keys: Keys, topic: str) -> str:
    """The Zenoh key of ``topic`` (the inverse of :func:`topic_of`)."""
    return keys.base + topic


def message_class(topic: str) -> type[BaseModel] | None:
    """The message a topic carries (:data:`TOPIC_MESSAGES`), ``None`` for a topic of no message."""
    for pattern, cls in _PATTERNS:
        if pattern.match(topic):
            return cls
    return None


def schema_name(cls: type[BaseModel]) -> str:
    """The schema's name in Foxglove and MCAP: ``mrr.<class>``."""
    return f"mrr.{cls.__name__}"


def json_schema(cls: type[BaseModel]) -> dict[str, Any]:
    """``cls``'s JSON schema with every ``$ref`` inlined (Foxglove reads no ``$ref``), titled ``mrr.<class>``."""
    schema = cls.model_json_schema(by_alias=True, mode="serialization")
    defs = schema.pop("$defs", {})

    def inline(node: Any) -> Any:
        if isinstance(node, dict):
            if "$ref" in node:
                name = node["$ref"].rsplit("/", 1)[-1]
                return inline(copy.deepcopy(defs[name]))
            return {k: inline(v) for k, v in node.items()}
        if isinstance(node, list):
            return [inline(v) for v in node]
        return node

    out: dict[str, Any] = inline(schema)
    out["title"] = schema_name(cls)
    return out


def schema_of_topic(topic: str) -> tuple[str, dict[str, Any]]:
    """The schema's name and JSON schema for ``topic`` (the rejected topic's for a topic of no message)."""
    cls = message_class(topic)
    if cls is None:
        return REJECTED_SCHEMA["title"], REJECTED_SCHEMA
    return schema_name(cls), json_schema(cls)


def to_json(msg: BaseModel) -> dict[str, Any]:
    """A message as a JSON object (wire names; numbers as they are)."""
    out: dict[str, Any] = msg.model_dump(mode="json", by_alias=True)
    return out


def rejected_payload(key: str, payload: bytes, reason: str) -> dict[str, Any]:
    """The :data:`REJECTED_TOPIC` message for ``payload`` put on ``key``."""
    return {"key": key, "reason": reason, "payload_base64": base64.b64encode(payload).decode("ascii")}


def translate(keys: Keys, key: str, payload: bytes) -> TopicMessage | None:
    """A put on ``key`` as ``(topic, JSON object)``; ``None`` for a key that is no message's (tokens, queries).

    A payload that does not decode as its topic's message, or a sample holding a NaN or an
    infinity (JSON has neither), comes back on :data:`REJECTED_TOPIC`.
    """
    topic = topic_of(keys, key)
    if topic is None:
        return None
    cls = message_class(topic)
    if cls is None:
        return None
    try:
        # a sample by the agents' own rules: a NaN or an infinity is non_finite (JSON has neither)
        msg = decode_sample(payload) if cls is SampleMsg else decode(cls, payload)
    except WireError as exc:
        return REJECTED_TOPIC, rejected_payload(key, payload, str(exc))
    return topic, to_json(msg)


def translate_all(keys: Keys, key: str, payload: bytes) -> list[TopicMessage]:
    """A put on ``key`` as the messages it carries: :func:`translate`'s one, or a batch of residuals' residuals,
    each on ``/module/<id>/residual`` as :func:`to_json` writes a :class:`ResidualMsg` (a bad batch: one
    :data:`REJECTED_TOPIC` message)."""
    out = translate(keys, key, payload)
    if out is None:
        return []
    topic, msg = out
    if not topic.endswith("/residuals") or message_class(topic) is not ResidualBatchMsg:
        return [out]
    single = topic[: -len("s")]
    module = msg["module"]
    columns = [msg[name] for name in RESIDUAL_BATCH_COLUMNS]
    return [
        (single, {"module": module, **dict(zip(RESIDUAL_BATCH_COLUMNS, values, strict=True))})
        for values in zip(*columns, strict=True)
    ]
