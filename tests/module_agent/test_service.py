"""The agent service's pure helpers: a host's checkpoint file per module, module ranges in its log lines."""

from __future__ import annotations

import argparse

import pytest

from module_agent.service import _ranges, checkpoint_path
from mrr_cli.args import module_ids, module_set


@pytest.mark.parametrize(
    ("text", "ids"),
    [("1", [1]), ("1-4", [1, 2, 3, 4]), ("1,3,5-7", [1, 3, 5, 6, 7]), (" 2 , 1 ", [1, 2]), ("7-7", [7])],
)
def test_module_sets_take_ids_and_ranges(text: str, ids: list[int]) -> None:
    assert module_set(text) == ids


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("0", "'0' is not one"),
        ("3-1", "'3-1' is not one"),
        ("1-", "'1-' is not one"),
        ("a", "'a' is not one"),
        ("", "'' is not one"),
        ("1-3,2", "module(s) [2] given twice"),
        ("1-200000", "more than 100000 modules"),
    ],
)
def test_module_sets_refuse_what_is_not_one_by_name(text: str, why: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError) as info:
        module_set(text)
    assert why in str(info.value)


@pytest.mark.parametrize(
    ("text", "ids"), [("1,2", [1, 2]), ("1-7", [1, 2, 3, 4, 5, 6, 7]), ("3,1-2", [1, 2, 3]), ("", [])]
)
def test_the_other_module_options_take_the_same_forms_and_none(text: str, ids: list[int]) -> None:
    # --expect, --modules: what --module takes, or nothing at all
    assert module_ids(text) == ids
    with pytest.raises(argparse.ArgumentTypeError, match="'x' is not one"):
        module_ids("1,x")


def test_a_hosts_checkpoint_names_one_file_per_module() -> None:
    assert checkpoint_path("ckpt/agent{module}.json", 7, hosted=32) == "ckpt/agent7.json"
    assert checkpoint_path("agent.json", 1, hosted=1) == "agent.json"  # one module: the file as given
    with pytest.raises(ValueError, match="2 modules would share one file"):
        checkpoint_path("agent.json", 1, hosted=2)


@pytest.mark.parametrize(("ids", "text"), [([1], "1"), ([1, 2, 3], "1-3"), ([1, 2, 3, 5, 7, 8], "1-3,5,7-8")])
def test_ranges_are_written_as_they_are_given(ids: list[int], text: str) -> None:
    assert _ranges(ids) == text
    assert module_set(text) == ids


@pytest.mark.parametrize(
    ("hosted", "modules", "one"),
    [(1, 1, False), (1, 64, False), (2, 3, True), (3, 3, True), (16, 64, True), (15, 64, False), (2, 64, False)],
)
def test_a_host_takes_one_subscription_from_a_quarter_of_the_robot_on(hosted: int, modules: int, one: bool) -> None:
    from module_agent.service import one_subscription

    assert one_subscription(hosted, modules) is one
