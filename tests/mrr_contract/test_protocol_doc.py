"""docs/protocol.md and mrr_contract.wire describe the same protocol: every key, message and field in one is in
the other, under the same names."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from pydantic import BaseModel

from mrr_contract import wire

DOC = (Path(__file__).resolve().parents[2] / "docs" / "protocol.md").read_text()
MODELS = {
    name: obj for name in wire.__all__ if isinstance(obj := getattr(wire, name), type) and issubclass(obj, BaseModel)
}


def table_after(heading: str) -> list[list[str]]:
    """The rows (cells stripped, header and rule left out) of the first table after ``heading``."""
    start = DOC.index(heading + "\n")
    rows: list[list[str]] = []
    for line in DOC[start:].splitlines()[1:]:
        if line.startswith("|"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif rows or line.startswith("#"):
            break
    return rows[2:]  # past the header and the |---| rule


def code(cell: str) -> str:
    m = re.fullmatch(r"`([^`]+)`", cell)
    return m.group(1) if m else ""


def test_the_keys_table_is_the_routes() -> None:
    rows = table_after("## Keys")
    doc = {code(r[0]): (r[1], code(r[2]) or None, code(r[3]) or None) for r in rows}
    code_routes = {
        r.key: (r.kind, r.message.__name__ if r.message else None, r.reply.__name__ if r.reply else None)
        for r in wire.ROUTES
    }
    assert doc == code_routes
    assert set(code_routes) == set(wire.KEY_TEMPLATES.values())  # and every key Keys builds is a route


def test_every_message_has_a_section_and_every_section_a_message() -> None:
    sections = set(re.findall(r"^### `(\w+)`$", DOC, flags=re.M))
    assert sections == set(MODELS)
    routed = {m.__name__ for r in wire.ROUTES for m in (r.message, r.reply) if m is not None}
    assert routed <= sections


@pytest.mark.parametrize("name", sorted(MODELS))
def test_a_sections_fields_are_the_models(name: str) -> None:
    documented = [code(r[0]) for r in table_after(f"### `{name}`")]
    fields = [f.alias or k for k, f in MODELS[name].model_fields.items()]
    assert documented == fields  # the same fields, in the same order


def test_the_event_kinds_and_states_listed_are_the_contracts() -> None:
    event_kinds = next(r[2] for r in table_after("### `EventMsg`") if code(r[0]) == "kind")
    assert set(re.findall(r"`(\w+)`", event_kinds)) == set(wire.EVENT_KINDS)
    states = next(r[2] for r in table_after("### `HealthMsg`") if code(r[0]) == "state")
    assert set(re.findall(r"`(\w+)`", states)) == set(wire.DETECTOR_STATES)
