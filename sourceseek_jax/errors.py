"""Errors the user sees, and how they are printed: one line, exit code 2.

Every command (``train.py``, ``evaluate``, ``render``) reports bad input as
``<prog>: error: <one line>`` on stderr and exits with ``EXIT_USAGE``; the
line names the field, flag or file and what is allowed.  Imports nothing.
"""

from __future__ import annotations

import sys

#: Exit code of a command refused for its input.
EXIT_USAGE = 2


class UsageError(Exception):
    """Bad input from the command line: printed as one line, exit code 2."""


def one_line(message: object) -> str:
    """``message`` as one printable line: characters that would break or hide
    it (newlines, other line separators, control characters from a path or a
    value) are written as their escapes."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in str(message))


def report(prog: str, error: object) -> int:
    """Prints ``prog: error: <error as one line>`` on stderr; returns ``EXIT_USAGE``."""
    print(f"{prog}: error: {one_line(error)}", file=sys.stderr)
    return EXIT_USAGE
