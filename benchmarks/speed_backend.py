"""Speed benchmark of a disparity backend on a synthetic pair with exact signed GT; prints JSON.

Usage (from the repository root)::

    python benchmarks/speed_backend.py --model sgbm --size 1920x1080 --range -100 100 --repeat 3

Same as ``stereo2view eval speed``: seconds per ``backend.estimate`` call (after one untimed
warm-up under tracemalloc), peak RSS (getrusage), the tracemalloc peak, and accuracy on the
synthetic GT. See :mod:`stereo2view.evaluation.speed`.
"""

from __future__ import annotations

import logging
import sys

from stereo2view.cli import eval_cmd


def main(argv: list[str]) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    args = eval_cmd.parse_args(["eval", "speed", *argv])
    print(eval_cmd.to_json(eval_cmd.compute(args)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
