"""Disparity accuracy benchmark: ``stereo2view eval disparity`` printing the table, then JSON.

Usage (from the repository root)::

    python benchmarks/eval_disparity.py middlebury2006 motorcycle --model sgbm --protocol plain shift range

Takes the arguments of ``stereo2view eval disparity`` (see ``--help``); ``--json`` prints JSON only.
"""

from __future__ import annotations

import logging
import sys

from stereo2view.cli import eval_cmd


def main(argv: list[str]) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    args = eval_cmd.parse_args(["eval", "disparity", *argv])
    result = eval_cmd.compute(args)
    if not args.json:
        print(eval_cmd.format_disparity_table(result))
        print()
    print(eval_cmd.to_json(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
