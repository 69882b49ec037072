"""``exoffc_core.user_files``: what a file from a user's directory must be before exoffc parses it."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from exoffc_core.user_files import UnreadableFile, json_depth, parse_json, read_regular_file


def test_a_regular_file_is_read_up_to_its_cap_and_refused_past_it(tmp_path: Path) -> None:
    f = tmp_path / "f.json"
    f.write_bytes(b"x" * 100)
    assert read_regular_file(f, 100) == b"x" * 100
    with pytest.raises(UnreadableFile, match="larger than the 99 bytes allowed"):
        read_regular_file(f, 99)


@pytest.mark.parametrize(
    ("kind", "reason"), [("directory", "a directory"), ("fifo", "a FIFO"), ("missing", "No such file")]
)
def test_what_is_not_a_regular_file_is_refused_naming_it(tmp_path: Path, kind: str, reason: str) -> None:
    p = tmp_path / "thing.json"
    if kind == "directory":
        p.mkdir()
    elif kind == "fifo":
        os.mkfifo(p)
    with pytest.raises(UnreadableFile, match=rf"thing\.json: .*{reason}"):
        read_regular_file(p, 1000)


def test_depth_counts_brackets_outside_strings_only() -> None:
    assert json_depth(b"") == 0 and json_depth(b"1") == 0
    assert json_depth(b'{"a": [1, {"b": []}]}') == 4
    assert json_depth(b'["]]]", "[[[[", "\\"[[[["]') == 1
    assert json_depth(b"[" * 65 + b"]" * 65) == 65
    assert parse_json("[" * 64 + "]" * 64, "x") is not None
    with pytest.raises(UnreadableFile, match="nested 65 levels deep"):
        parse_json("[" * 65 + "]" * 65, "x")


def test_duplicate_keys_are_refused_at_any_depth_and_distinct_ones_kept() -> None:
    assert parse_json('{"a": {"b": 1, "c": 2}, "d": [{"b": 3}, {"b": 4}]}', "x") == {
        "a": {"b": 1, "c": 2},
        "d": [{"b": 3}, {"b": 4}],
    }
    with pytest.raises(UnreadableFile, match="the key 'b' appears twice"):
        parse_json('{"a": [{"b": 1, "b": 2}]}', "x")
