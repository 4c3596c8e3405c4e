"""No Docker engine runs here: the files are parsed, and every command in them checked as the containers run it."""

from __future__ import annotations

import shlex
import tomllib
from pathlib import Path
from typing import Any

import pytest
import yaml

from mrr_cli.main import build_parser

DOCKER = Path(__file__).resolve().parents[2] / "docker"


def compose() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    return data


def mrr_services() -> list[tuple[str, list[str]]]:
    return [
        (name, svc["command"]) for name, svc in compose()["services"].items() if svc.get("image") == "mrr-fdi:latest"
    ]


def test_compose_has_the_router_and_every_service() -> None:
    services = compose()["services"]
    assert services["zenohd"]["image"].startswith("eclipse/zenoh")
    names = {name for name, _ in mrr_services()}
    assert {"supervisor", "agent1", "agent2", "sim", "dashboard", "foxglove"} <= names


def test_the_views_are_published_on_the_hosts_loopback_and_the_dashboard_asks_for_a_token() -> None:
    services = compose()["services"]
    for name in ("dashboard", "foxglove"):
        ports = services[name]["ports"]
        assert ports and all(p.startswith("127.0.0.1:") for p in ports), name
        args = build_parser().parse_args(services[name]["command"])
        container_port = int(ports[0].rsplit(":", 1)[1])
        assert args.port == container_port, name
    # off loopback inside its container the dashboard needs a token: compose refuses to start without one
    assert services["dashboard"]["environment"]["MRR_DASHBOARD_TOKEN"].startswith("${MRR_DASHBOARD_TOKEN:?")


@pytest.mark.parametrize(("name", "command"), mrr_services())
def test_every_command_is_a_valid_mrr_invocation(name: str, command: list[str]) -> None:
    args = build_parser().parse_args(command)  # exits (fails the test) on an invalid invocation
    if hasattr(args, "connect"):
        # every service reaches the router by its compose name and port
        listen = compose()["services"]["zenohd"]["command"]
        port = listen[listen.index("--listen") + 1].rsplit(":", 1)[1]
        assert args.connect == [f"tcp/zenohd:{port}"], name


def test_agents_cover_the_supervisors_expected_modules() -> None:
    services = compose()["services"]
    cmds = dict(mrr_services())
    expected = build_parser().parse_args(cmds["supervisor"]).expect

    def modules(names: list[str]) -> list[int]:
        # an agent serves one module or, as a host, several (--module 1-32)
        return sorted(m for n in names for m in build_parser().parse_args(cmds[n]).module)

    agents = [n for n in cmds if n.startswith("agent")]
    one_each = [n for n in agents if not services[n].get("profiles")]
    host = [n for n in agents if "host" in services[n].get("profiles", [])]
    # by default an agent process per module; with --profile host (and agent1, agent2 scaled to 0) one host
    assert modules(one_each) == expected
    assert host and modules(host) == expected
    assert all(len(build_parser().parse_args(cmds[n]).module) > 1 for n in host)


def test_dockerfile_installs_the_package_and_runs_mrr() -> None:
    text = (DOCKER / "Dockerfile").read_text()
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    assert lines[0].startswith("FROM python:3.11")
    copied = {shlex.split(ln)[1] for ln in lines if ln.startswith("COPY")}
    # every package the wheel is built from (pyproject.toml), the configs it ships, and the project file
    project = tomllib.loads((DOCKER.parent / "pyproject.toml").read_text())
    packages = project["tool"]["hatch"]["build"]["targets"]["wheel"]["packages"]
    for package in (*packages, "configs", "pyproject.toml"):
        assert package in copied, package
    assert 'ENTRYPOINT ["mrr"]' in lines
    assert any(ln.startswith("RUN pip install") for ln in lines)
    # what the image copies exists in the repository
    root = DOCKER.parent
    for src in copied:
        assert (root / src).exists(), src
