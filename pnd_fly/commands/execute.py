"""`pnd-fly execute` (placeholder until its issue lands)."""

from __future__ import annotations

import argparse

from pnd_fly.errors import PndFlyError

HELP = "execute (not available yet)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    pass


def run(args: argparse.Namespace) -> int:
    raise PndFlyError("'execute' is not implemented yet")
