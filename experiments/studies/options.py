"""The argument types and options that several ``visloss`` commands share (each command module declares its
own arguments with them, in its ``add_arguments(parser)``)."""

from __future__ import annotations

import argparse


def _integer_at_least(least: int, text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= {least}, got {text!r}") from None
    if value < least:
        raise argparse.ArgumentTypeError(f"must be an integer >= {least}, got {value}")
    return value


def count(text: str) -> int:
    """An argparse type: an integer >= 0 (a seed, a number of cases)."""
    return _integer_at_least(0, text)


def positive(text: str) -> int:
    """An argparse type: an integer >= 1 (a batch size, a number of workers)."""
    return _integer_at_least(1, text)


def add_set(parser: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE`` (repeatable): a scenario field overridden by dotted path, as in sweep grids."""
    parser.add_argument("--set", action="append", metavar="KEY=VALUE", default=None,
                        help="override a scenario field by dotted path, as in sweep grids (repeatable), "
                             "e.g. --set control.avoid_collisions=false --set camera.feature_noise_px=0.5")


def add_no_progress(parser: argparse.ArgumentParser) -> None:
    """``--no-progress``: no progress bar."""
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
