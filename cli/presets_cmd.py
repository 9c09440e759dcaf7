"""``stereo2view presets [NAME]``: list the presets and the flags they stand for."""

from __future__ import annotations

import argparse
import textwrap

from ..config import list_presets, load_preset


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "presets",
        help="list the presets and what they set",
        description="List the built-in presets (presets/*.toml) with the flags each one stands for. "
        "Use one with 'stereo2view INPUT --preset NAME'; flags given on the command line override it.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("name", nargs="?", help="show one preset (name or .toml file) in full")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.name:
        preset = load_preset(args.name)
        print(f"{preset.name}: {preset.description}")
        print(f"  sets: {preset.as_flags() or '(nothing)'}")
        print(f"  from: {preset.path}")
        return 0
    presets = list_presets()
    width = max(len(p.name) for p in presets)
    for p in presets:
        print(f"{p.name:<{width}}  {p.as_flags()}")
        for line in textwrap.wrap(p.description, 88 - width):
            print(f"{'':<{width}}    {line}")
    return 0
