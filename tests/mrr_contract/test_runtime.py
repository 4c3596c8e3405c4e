"""What every service shares: callbacks that never raise, an answer to a failed query, one log format."""

from __future__ import annotations

import logging

import pytest

from mrr_contract.runtime import FORMAT, guarded, service_logger


def test_a_failing_callback_logs_one_line_and_answers_through_on_error(caplog: pytest.LogCaptureFixture) -> None:
    log = logging.getLogger("tests.guarded")
    answered: list[tuple[object, str]] = []

    @guarded(log, "a query", on_error=lambda query, exc: answered.append((query, str(exc))))
    def on_query(query: object) -> None:
        raise KeyError("boom")

    with caplog.at_level(logging.INFO, logger="tests.guarded"):
        on_query("the query")  # returns: the service goes on
    assert answered == [("the query", "'boom'")]
    errors = [r for r in caplog.records if r.levelno == logging.ERROR]
    assert [r.getMessage() for r in errors] == ["error handling a query: KeyError: 'boom'"]
    assert errors[0].exc_info is None  # the traceback only at DEBUG: bad input cannot flood the log


def test_an_answer_that_fails_too_is_logged_not_raised(caplog: pytest.LogCaptureFixture) -> None:
    log = logging.getLogger("tests.guarded")

    def refuse(_query: object, _exc: Exception) -> None:
        raise OSError("session closed")

    @guarded(log, "a query", on_error=refuse)
    def on_query(query: object) -> None:
        raise ValueError("bad")

    with caplog.at_level(logging.ERROR, logger="tests.guarded"):
        on_query(1)
    assert caplog.records[-1].getMessage() == "could not answer a query: OSError: session closed"


def test_a_good_callback_runs_as_it_is() -> None:
    seen: list[int] = []
    guarded(logging.getLogger("tests.guarded"), "a sample")(seen.append)(3)
    assert seen == [3]


def test_services_log_under_mrr_with_one_format() -> None:
    log = service_logger("agent.7")
    assert log.name == "mrr.agent.7"
    # pytest attaches its own capture handlers to non-propagating loggers that exist when a test starts (once
    # another test in this process has made the services' logger); those aside, one handler, in the format
    handlers = [h for h in logging.getLogger("mrr").handlers if type(h).__name__ != "LogCaptureHandler"]
    assert len(handlers) == 1 and handlers[0].formatter is not None and handlers[0].formatter._fmt == FORMAT
