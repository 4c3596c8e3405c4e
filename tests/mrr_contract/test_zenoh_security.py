"""The secured deployment's configurations: what each user may do, the files written, the shipped set."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import zenoh

from mrr_contract.config import default_config_path
from mrr_contract.zenoh_security import demo_passwords, random_passwords, roles, secured_deployment

ROBOT, MODULES = "paper_two_link", [1, 2, 3]
SHIPPED = Path(default_config_path("zenoh/router.json5")).parent


def json5(text: str) -> dict[str, Any]:
    # the generator writes JSON after one // comment line
    data: dict[str, Any] = json.loads("\n".join(line for line in text.splitlines() if not line.startswith("//")))
    return data


def files() -> dict[str, str]:
    return secured_deployment(ROBOT, MODULES, demo_passwords(list(roles(ROBOT, MODULES))))


def allowed(user: str, message: str, flow: str, key: str) -> bool:
    """Whether ``user`` has a rule for this message and flow whose key expression includes ``key``, by Zenoh's own
    key-expression matching (the router's ACL allows a message when a rule's key expression includes its key)."""
    target = zenoh.KeyExpr(key)
    return any(
        zenoh.KeyExpr(ke).includes(target)
        for r in roles(ROBOT, MODULES)[user]
        if message in r["messages"] and flow in r["flows"]
        for ke in r["key_exprs"]
    )


def test_the_matching_is_zenoh_s_own() -> None:
    # a single * is one chunk, never a slash (fnmatch's * would match across chunks), ** is any number of them
    assert zenoh.KeyExpr("a/*/c").includes(zenoh.KeyExpr("a/b/c"))
    assert not zenoh.KeyExpr("a/*").includes(zenoh.KeyExpr("a/b/c"))
    assert zenoh.KeyExpr("a/**").includes(zenoh.KeyExpr("a/b/c"))
    assert not zenoh.KeyExpr("a/b").includes(zenoh.KeyExpr("a/*"))


B = "mrr/paper_two_link"


@pytest.mark.parametrize(
    ("user", "message", "key", "ok"),
    [
        ("bus", "put", f"{B}/module/1/sample", True),
        ("bus", "put", f"{B}/module/1/health", False),
        ("module2", "put", f"{B}/module/2/sample", True),
        ("module2", "put", f"{B}/module/1/sample", False),
        ("agent1", "put", f"{B}/module/1/residual", True),
        ("agent1", "put", f"{B}/module/1/residuals", True),  # batched (--residual-batch)
        ("agent1", "put", f"{B}/module/2/residuals", False),
        ("agent1", "put", f"{B}/module/1/health", True),
        ("agent1", "put", f"{B}/module/2/health", False),
        ("agent1", "put", f"{B}/module/1/sample", False),
        ("agent1", "liveliness_token", f"{B}/agent/1", True),
        ("agent1", "liveliness_token", f"{B}/agent/2", False),
        ("agent2", "declare_subscriber", f"{B}/module/1/sample", False),
        ("supervisor", "put", f"{B}/supervisor/event", True),
        ("supervisor", "put", f"{B}/module/1/health", False),
        ("dashboard", "query", f"{B}/supervisor/health", True),
        ("dashboard", "query", f"{B}/module/1/status", True),
        ("dashboard", "query", f"{B}/module/1/reset", False),
        ("dashboard", "query", f"{B}/sim/inject", False),
        ("dashboard", "put", f"{B}/module/1/sample", False),
        ("dashboard", "put", f"{B}/module/1/health", False),
        ("dashboard", "declare_queryable", f"{B}/supervisor/health", False),
        ("dashboard", "liveliness_token", f"{B}/agent/3", False),
        ("ros2", "put", "0/diagnostics/diagnostic_msgs::msg::dds_::DiagnosticArray_/RIHS01_5a8a", True),
        ("ros2", "liveliness_token", "@ros2_lv/0/1234/0/1/MP/%/%/mrr_diagnostics/%diagnostics", True),
        ("ros2", "query", f"{B}/supervisor/health", True),
        ("ros2", "query", f"{B}/module/1/reset", False),
        ("ros2", "put", f"{B}/module/1/health", False),
        ("ros2", "put", "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df66", False),
        ("operator", "query", f"{B}/module/1/reset", True),
        ("operator", "query", f"{B}/sim/inject", True),
        ("operator", "put", f"{B}/module/1/sample", False),
        ("operator", "put", f"{B}/supervisor/event", False),
        ("dashboard", "reply", f"{B}/module/1/status", False),
        ("dashboard", "delete", f"{B}/module/1/sample", False),
        # a host of agents: every module agent's rights on one session, and one subscription to all samples
        ("host", "declare_subscriber", f"{B}/module/*/sample", True),
        ("host", "declare_subscriber", f"{B}/module/2/sample", True),
        ("host", "put", f"{B}/module/1/residual", True),
        ("host", "put", f"{B}/module/1/residuals", True),
        ("host", "put", f"{B}/module/3/health", True),
        ("host", "declare_queryable", f"{B}/module/2/reset", True),
        ("host", "liveliness_token", f"{B}/agent/3", True),
        ("host", "put", f"{B}/module/1/sample", False),
        ("host", "put", f"{B}/supervisor/event", False),
        ("host", "liveliness_token", f"{B}/supervisor", False),
        ("host", "query", f"{B}/sim/inject", False),
        ("host", "declare_subscriber", f"{B}/module/1/health", False),
    ],
)
def test_each_user_may_send_only_what_its_role_needs(user: str, message: str, key: str, ok: bool) -> None:
    assert allowed(user, message, "ingress", key) is ok


@pytest.mark.parametrize(
    ("user", "message", "key", "ok"),
    [
        ("agent1", "put", f"{B}/module/1/sample", True),  # its samples
        ("agent1", "put", f"{B}/module/2/sample", False),  # not another module's
        ("agent1", "query", f"{B}/module/*/status", True),  # one query to every agent
        ("agent1", "query", f"{B}/supervisor/health", False),
        ("supervisor", "put", f"{B}/module/2/health", True),
        ("supervisor", "put", f"{B}/module/2/residual", False),
        ("bus", "query", f"{B}/sim/plug", True),
        ("bus", "declare_subscriber", f"{B}/module/*/sample", True),  # who listens to what it publishes
        ("dashboard", "put", f"{B}/module/1/residual", True),  # readers read
        ("dashboard", "query", f"{B}/module/1/status", False),  # but answer nothing
    ],
)
def test_each_user_receives_only_what_its_role_needs(user: str, message: str, key: str, ok: bool) -> None:
    assert allowed(user, message, "egress", key) is ok


def test_the_router_denies_by_default_and_every_user_has_one_policy() -> None:
    router = json5(files()["router.json5"])
    acl = router["access_control"]
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    ids = [r["id"] for r in acl["rules"]]
    assert len(ids) == len(set(ids))
    users = set(roles(ROBOT, MODULES))
    assert {s["id"] for s in acl["subjects"]} == users
    for p in acl["policies"]:
        assert set(p["rules"]) <= set(ids) and len(p["subjects"]) == 1
    assert router["scouting"]["multicast"]["enabled"] is False


def test_every_user_has_a_client_file_with_its_password_and_the_dictionary_lists_them() -> None:
    f = files()
    dictionary = dict(line.split(":", 1) for line in f["credentials.txt"].splitlines())
    for user in roles(ROBOT, MODULES):
        client = json5(f[f"{user}.json5"])
        auth = client["transport"]["auth"]["usrpwd"]
        assert auth["user"] == user and dictionary[user] == auth["password"]
        assert client["mode"] == "client"


def test_missing_or_unusable_passwords_are_refused_by_name() -> None:
    users = list(roles(ROBOT, MODULES))
    with pytest.raises(ValueError, match="agent3"):
        secured_deployment(ROBOT, MODULES, {u: "pw" for u in users if u != "agent3"})
    with pytest.raises(ValueError, match="'bus'"):
        secured_deployment(ROBOT, MODULES, {**demo_passwords(users), "bus": "a:b"})


def test_random_passwords_differ() -> None:
    pw = random_passwords(["a", "b"])
    assert pw["a"] != pw["b"] and len(pw["a"]) >= 20


def test_the_shipped_configs_are_the_generators_output() -> None:
    """configs/zenoh is `mrr secure-config --demo-passwords --out configs/zenoh`; regenerate it when roles change."""
    f = files()
    assert sorted(p.name for p in SHIPPED.iterdir()) == sorted(f)
    for name, text in f.items():
        assert (SHIPPED / name).read_text() == text, name
