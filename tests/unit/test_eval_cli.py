"""`stereo2view eval` sub-commands through cli.eval_cmd's stand-alone parser."""

import json

import pytest
from stereo2view.cli import eval_cmd

from stereo2view.errors import S2VError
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


def test_speed_takes_backend_options(capsys):
    base = ["eval", "speed", "--size", "64x40", "--range", "-6", "6", "--repeat", "1", "--no-trace-memory"]
    args = eval_cmd.parse_args([*base, "--model-option", "sgbm.block_size=7"])
    assert args.func(args) == 0 and json.loads(capsys.readouterr().out)["model"] == "sgbm"
    args = eval_cmd.parse_args([*base, "--model-option", "sgbm.block_size=-3"])
    with pytest.raises(S2VError, match="block_size"):
        args.func(args)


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


def test_model_options_reach_one_backend_and_bad_ones_are_named():
    from stereo2view.errors import S2VError

    opts = eval_cmd.backend_options(
        ["sgbm.block_size=7", "sgbm.lr_tol=0.5", "learned.edge_median=0"], ["sgbm", "learned"]
    )
    assert opts == {"sgbm": {"block_size": 7, "lr_tol": 0.5}, "learned": {"edge_median": 0}}
    with pytest.raises(S2VError, match="MODEL one of --model"):
        eval_cmd.backend_options(["learned.edge_median=0"], ["sgbm"])
    with pytest.raises(S2VError, match="KEY=VALUE"):
        eval_cmd.backend_options(["sgbm.block_size"], ["sgbm"])
    if not dataset_available("motorcycle"):
        pytest.skip("motorcycle DEV data not found")
    base = ["eval", "disparity", "motorcycle", "--protocol", "plain", "--json"]
    plain, changed = (
        eval_cmd.compute(eval_cmd.parse_args([*base, *extra]))
        for extra in ([], ["--model-option", "sgbm.block_size=9"])
    )
    rec = [
        r["datasets"]["motorcycle"]["mean"]["sgbm"]["plain"]["dense"]["all"]["bad2"] for r in (plain, changed)
    ]
    assert rec[0] != rec[1]  # the option reached the backend
    with pytest.raises(S2VError, match="unexpected keyword"):
        eval_cmd.compute(eval_cmd.parse_args([*base, "--model-option", "sgbm.nope=1"]))
