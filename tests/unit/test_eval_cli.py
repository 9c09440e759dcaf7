"""`stereo2view eval` sub-commands through cli.eval_cmd's stand-alone parser."""

import json

import pytest
from stereo2view.cli import eval_cmd

from stereo2view.evaluation.datasets import dataset_available


def test_parser_defaults():
    a = eval_cmd.parse_args(["eval", "disparity"])
    assert a.datasets == [] and a.model == ["sgbm"] and a.protocol == ["plain", "shift", "range"]
    assert a.func is eval_cmd.run
    a = eval_cmd.parse_args(["eval", "views", "--model", "gt", "dissolve"])
    assert a.dataset == "middlebury2006" and a.model == ["gt", "dissolve"]
    a = eval_cmd.parse_args(["eval", "speed", "--size", "64x32", "--range", "-4", "4"])
    assert a.size == (64, 32) and a.range == [-4.0, 4.0]
    with pytest.raises(SystemExit):
        eval_cmd.parse_args(["eval", "speed", "--size", "64by32"])


def test_speed_json(capsys):
    args = eval_cmd.parse_args(["eval", "speed", "--size", "64x40", "--range", "-6", "6", "--repeat", "1"])
    assert args.func(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["size"] == [64, 40] and len(out["seconds"]) == 1 and out["peak_rss_mib"] > 0


def test_disparity_table_and_json(capsys):
    if not dataset_available("motorcycle"):
        pytest.skip("motorcycle DEV data not found")
    base = ["eval", "disparity", "motorcycle", "--protocol", "plain", "shift"]
    args = eval_cmd.parse_args(base)
    assert args.func(args) == 0
    table = capsys.readouterr().out
    assert "motorcycle (1 sample" in table and "shift" in table and "|Δbad2|" in table
    args = eval_cmd.parse_args([*base, "--json"])
    args.func(args)
    out = json.loads(capsys.readouterr().out)
    rec = out["datasets"]["motorcycle"]["mean"]["sgbm"]
    assert rec["plain"]["dense"]["all"]["bad2"] < 20 and "delta_bad2" in rec["shift"]
