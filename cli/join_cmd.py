"""``stereo2view join OUTPUT``: assemble what ``--segment K/N`` jobs wrote.

Every job of a split conversion leaves its video segments in ``<output>.parts/`` and its frame
and EXR files in their folders; ``join`` remuxes the segments with the source audio by stream
copy (nothing is re-encoded) and removes the bookkeeping. It refuses, naming them, when segments
are missing, so it can be run after the array job and again after the failed jobs are rerun.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..io.segments import join_output


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "join",
        help="assemble the outputs of --segment K/N jobs",
        description="Join the video segments under OUTPUT.parts/ (or every *.parts folder in the "
        "output folder OUTPUT) with the source audio by stream copy, and finish the frame/EXR "
        "folders the --segment jobs wrote. OUTPUT is the -o of the jobs (or the path they logged).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("output", metavar="OUTPUT", help="the video or output folder of the --segment jobs")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    for path in join_output(Path(args.output)):
        print(path)
    return 0
