"""The CLI's shared output helper: ``--json`` gives one JSON object, otherwise one formatted line per key."""

from __future__ import annotations

import json

from go2_safety.cli_args import print_result


def test_json_is_one_object_on_one_line(capsys):
    print_result({"a": 1, "b": [0.5, None]}, True)
    out = capsys.readouterr().out
    assert out == '{"a": 1, "b": [0.5, null]}\n' and json.loads(out) == {"a": 1, "b": [0.5, None]}


def test_table_lines_use_the_given_format(capsys):
    print_result({"p50_ms": 1.5, "n": 3}, False, "{k:>8}: {v}")
    assert capsys.readouterr().out == "  p50_ms: 1.5\n       n: 3\n"
    print_result({"x": "y"}, False)
    assert capsys.readouterr().out == "x: y\n"
