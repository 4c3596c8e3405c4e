"""The dashboard's page and its vendored library: nothing loaded from elsewhere, the files as published."""

from __future__ import annotations

import hashlib
import re

import pytest

from live_view.dashboard import STATIC, STATIC_FILES
from live_view.hosts import is_loopback, url_host

# the npm package's files, as vendor/README.md records them
VENDORED = {
    "vendor/uPlot.iife.min.js": "19c8d4c6ad88929a79f4ae49d6f7161566dfd0ba3d15cc495e974f787eb78f1f",
    "vendor/uPlot.min.css": "df630c6a8d6f8eeaff264b50f73ce5b114f646ffd9a0bb74f049b0a00135fa04",
}


def test_every_file_the_page_may_load_is_there_and_the_vendored_ones_are_as_published() -> None:
    for name in STATIC_FILES:
        assert (STATIC / name).is_file(), name
    for name, digest in VENDORED.items():
        assert hashlib.sha256((STATIC / name).read_bytes()).hexdigest() == digest, name
    licence = (STATIC / "vendor/uPlot.LICENSE").read_text()
    assert "MIT License" in licence and "Leon Sorokin" in licence
    readme = (STATIC / "vendor/README.md").read_text()
    assert all(d in readme for d in VENDORED.values()) and "1.6.32" in readme


def test_the_page_loads_only_its_own_files() -> None:
    html = (STATIC / "index.html").read_text()
    refs = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert refs, "no references found"
    for ref in refs:
        # its own files, or the empty inline icon
        assert ref == "data:," or ref.startswith("/static/"), ref
        if ref.startswith("/static/"):
            assert ref[len("/static/") :] in STATIC_FILES, ref
    assert "<script>" not in html  # no inline script: the Content-Security-Policy allows none
    js = (STATIC / "dashboard.js").read_text()
    assert "http://" not in js and "https://" not in js


@pytest.mark.parametrize(
    ("host", "loopback"),
    [
        ("127.0.0.1", True),
        ("127.0.0.2", True),
        ("::1", True),
        ("[::1]", True),
        ("localhost", True),
        ("0.0.0.0", False),
        ("192.168.1.20", False),
        ("robot.example", False),
        ("", False),
    ],
)
def test_loopback_is_told_apart(host: str, loopback: bool) -> None:
    assert is_loopback(host) is loopback


def test_an_ipv6_address_goes_into_a_url_in_brackets() -> None:
    assert url_host("::1") == "[::1]" and url_host("[::1]") == "[::1]" and url_host("127.0.0.1") == "127.0.0.1"
