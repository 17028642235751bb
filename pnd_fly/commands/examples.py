"""`pnd-fly examples -o DIR`: copy the example buildings (house, tower) shipped with pnd-fly as
DIR/house.ply and DIR/tower.ply, the same bytes on every machine."""

from __future__ import annotations

import argparse

HELP = (
    "copy the example building meshes shipped with pnd-fly (house with wing and overhangs, "
    "crenellated tower) into a folder"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-o", "--out", default="examples", help="output folder (default %(default)s)"
    )


def run(args: argparse.Namespace) -> int:
    from pnd_fly.examples import write_examples
    from pnd_fly.jsonfile import check_output_dir

    check_output_dir(args.out)
    for path in write_examples(args.out):
        print(path)
    return 0
