"""`pnd-fly sim` (placeholder until its issue lands)."""

from __future__ import annotations

import argparse

from pnd_fly.errors import PndFlyError

HELP = "sim (not available yet)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    pass


def run(args: argparse.Namespace) -> int:
    raise PndFlyError("'sim' is not implemented yet")
