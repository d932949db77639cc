"""What every runnable script in ``scripts/`` shares: the command line's contract. Every failure is one line
on stderr and an exit status (2 for bad input, 1 for the machine or a failed step, 130 for Ctrl-C), never a
traceback; a bad argument is one line too, not argparse's usage block.

    if __name__ == "__main__":
        sys.exit(run_main(main))
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from introspect.errors import MachineFault, UsageError, os_error_line
from introspect.options import ConfigError


class Failed(Exception):
    """A step the script ran failed (a run, a draw): exit 1, ``failed: <message>``."""


class Parser(argparse.ArgumentParser):
    """argparse with the one-line error: ``PROG: error: <message>`` and exit 2 (its sub-parsers too)."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {' '.join(message.split())}\n")
        raise SystemExit(2)


def positive_int(text: str) -> int:
    """An argparse type: an integer ≥ 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def seed_int(text: str) -> int:
    """An argparse type: an integer ≥ 0 (a seed, or a count that may be 0)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def unit_float(text: str) -> float:
    """An argparse type: a finite number in [0, 1] (a noise level)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise argparse.ArgumentTypeError(f"must be a finite number in [0, 1], got {text}")
    return value


def run_main(main: Callable[[], int | None], prog: str | None = None, interrupted: str = "interrupted") -> int:
    """``main()``'s exit status (None is 0), with every failure as one line on stderr: exit 2 for bad input
    (UsageError, a config field out of bounds), 1 for the machine (MachineFault, a full disk, no
    permission) or a failed step (:class:`Failed`), 130 for Ctrl-C (``interrupted``: what that line says)."""
    prog = prog or Path(sys.argv[0]).name
    try:
        return main() or 0
    except (UsageError, ConfigError) as exc:
        status, line = 2, f"error: {exc}"
    except (MachineFault, Failed) as exc:
        status, line = 1, f"failed: {exc}"
    except MemoryError:
        status, line = 1, "failed: out of memory"
    except OSError as exc:
        status, why = os_error_line(exc)
        line = f"{'failed' if status == 1 else 'error'}: {why}"
    except KeyboardInterrupt:
        status, line = 130, interrupted
    sys.stderr.write(f"{prog}: {' '.join(line.split())}\n")
    return status
