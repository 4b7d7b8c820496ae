"""``usv-formation run``: the distributed formation (issue "distributed ROS 2 system")."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``run`` subcommand to the CLI (not yet implemented: nothing is added)."""
