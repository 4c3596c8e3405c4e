"""The --mode/--connect/--listen/--config helper."""

from __future__ import annotations

import argparse
import json

import pytest

from mrr_contract.errors import ConfigError
from mrr_contract.zenoh_session import DEFAULT_ENDPOINT, add_zenoh_arguments, zenoh_config


def parse(*argv: str, mode: str = "client") -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_zenoh_arguments(p, default_mode=mode)
    return p.parse_args(argv)


def get(conf, key: str):
    return json.loads(conf.get_json(key))


def test_defaults_connect_to_the_local_router_without_scouting() -> None:
    conf = zenoh_config(parse())
    assert get(conf, "mode") == "client"
    assert get(conf, "connect/endpoints") == [DEFAULT_ENDPOINT]
    assert get(conf, "scouting/multicast/enabled") is False


def test_mrr_connect_names_the_default_endpoints(monkeypatch: pytest.MonkeyPatch) -> None:
    # what `mrr demo` prints when 7447 is taken: every client command then reaches its router as written
    monkeypatch.setenv("MRR_CONNECT", "tcp/127.0.0.1:40001, tcp/127.0.0.1:40002")
    assert get(zenoh_config(parse()), "connect/endpoints") == ["tcp/127.0.0.1:40001", "tcp/127.0.0.1:40002"]
    # --connect still wins, and a router or a listener connects to nothing by default
    assert get(zenoh_config(parse("-e", "tcp/127.0.0.1:1")), "connect/endpoints") == ["tcp/127.0.0.1:1"]
    assert get(zenoh_config(parse(mode="router")), "connect/endpoints") == []
    monkeypatch.setenv("MRR_CONNECT", " ")
    assert get(zenoh_config(parse()), "connect/endpoints") == [DEFAULT_ENDPOINT]


def test_explicit_endpoints_and_router_mode() -> None:
    conf = zenoh_config(parse("--listen", "tcp/127.0.0.1:7999", mode="router"))
    assert get(conf, "mode") == "router"
    assert get(conf, "listen/endpoints") == ["tcp/127.0.0.1:7999"]
    conf = zenoh_config(parse("--mode", "peer", "-e", "tcp/127.0.0.1:1", "-e", "tcp/127.0.0.1:2"))
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]


def test_bad_config_file_and_endpoint_are_named(tmp_path) -> None:
    bad = tmp_path / "z.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ConfigError, match="not a Zenoh configuration"):
        zenoh_config(parse("--config", str(bad)))
    with pytest.raises(ConfigError, match="connect/endpoints"):
        zenoh_config(parse("--connect", "nonsense"))


def test_files_a_config_names_are_taken_relative_to_that_file(tmp_path) -> None:
    cfg = tmp_path / "deploy" / "router.json5"
    cfg.parent.mkdir()
    cfg.write_text(
        '{mode: "router", transport: {auth: {usrpwd: {dictionary_file: "credentials.txt"}},'
        ' link: {tls: {root_ca_certificate: "/abs/ca.pem", listen_certificate: "certs/router.pem"}}}}'
    )
    conf = zenoh_config(parse("--config", str(cfg), mode="router"))
    assert get(conf, "transport/auth/usrpwd/dictionary_file") == str(cfg.parent / "credentials.txt")
    assert get(conf, "transport/link/tls/listen_certificate") == str(cfg.parent / "certs" / "router.pem")
    assert get(conf, "transport/link/tls/root_ca_certificate") == "/abs/ca.pem"  # absolute: as written


def test_a_config_files_endpoints_stand_unless_connect_is_given(tmp_path) -> None:
    cfg = tmp_path / "client.json5"
    cfg.write_text('{mode: "client", connect: {endpoints: ["tls/robot:7447"]}}')
    assert get(zenoh_config(parse("--config", str(cfg))), "connect/endpoints") == ["tls/robot:7447"]
    conf = zenoh_config(parse("--config", str(cfg), "--connect", "tcp/127.0.0.1:9"))
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:9"]
    bare = tmp_path / "bare.json5"
    bare.write_text('{mode: "client"}')
    assert get(zenoh_config(parse("--config", str(bare))), "connect/endpoints") == [DEFAULT_ENDPOINT]


def test_no_router_at_the_endpoint_is_named_in_the_error() -> None:
    from mrr_cli.processes import free_port
    from mrr_contract.zenoh_session import RouterUnreachableError, open_session

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with pytest.raises(RouterUnreachableError, match=f"no Zenoh router reachable at {endpoint} within 0.3 s"):
        open_session(zenoh_config(parse("--connect", endpoint)), wait=0.3, what="test")
