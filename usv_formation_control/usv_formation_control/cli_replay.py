"""``usv-formation replay | verify | play``: analysis of recorded bags (issue "replay")."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add the bag subcommands to the CLI (not yet implemented: nothing is added)."""
