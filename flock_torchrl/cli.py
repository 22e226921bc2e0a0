"""What the command-line entry points share: argparse types that name a bad value, one-line failures, warnings on
stderr. Library code raises; only the commands (flock-export, flock-report) print, through these."""
from __future__ import annotations

import argparse
import logging
import sys
from typing import NoReturn


def positive_int(text: str) -> int:
    """An argparse ``type``: an integer of at least 1; else an error naming the value.

    Examples:
        >>> positive_int("3")
        3
        >>> positive_int("0")
        Traceback (most recent call last):
        ...
        argparse.ArgumentTypeError: must be an integer >= 1, got '0'
    """
    return _int_at_least(text, 1)


def non_negative_int(text: str) -> int:
    """An argparse ``type``: an integer of at least 0; else an error naming the value.

    Examples:
        >>> non_negative_int("0")
        0
        >>> non_negative_int("-5")
        Traceback (most recent call last):
        ...
        argparse.ArgumentTypeError: must be an integer >= 0, got '-5'
    """
    return _int_at_least(text, 0)


def _int_at_least(text: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or value < low:
        raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}")
    return value


def one_line(message: object) -> str:
    """The first line of a message: what a command prints (the rest of a torch error is a paragraph of advice).

    Examples:
        >>> one_line("checkpoint 'x' is corrupt: invalid load key\\n\\nmore prose")
        "checkpoint 'x' is corrupt: invalid load key"
    """
    lines = [line.strip() for line in str(message).strip().splitlines()]
    return lines[0] if lines else type(message).__name__


def fail(message: object) -> NoReturn:
    """The end of a command that cannot go on: ``error: <message>`` on one line of stderr, exit status 2."""
    print(f"error: {one_line(message)}", file=sys.stderr)
    raise SystemExit(2)


class _LevelPrefix(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return f"{record.levelname.lower()}: {record.getMessage()}"


def show_warnings() -> None:
    """Makes the warnings of flock_torchrl (a skipped run, a skipped checkpoint) reach stderr, as
    ``warning: <message>``, when nothing has configured logging (as under a console script); a no-op otherwise.

    The handler takes warnings and errors only: a library that logs its own INFO lines and lets them propagate
    (torchrl) is not echoed a second time.
    """
    root = logging.getLogger()
    if root.handlers:
        return
    handler = logging.StreamHandler()
    handler.setLevel(logging.WARNING)
    handler.setFormatter(_LevelPrefix())
    root.addHandler(handler)
