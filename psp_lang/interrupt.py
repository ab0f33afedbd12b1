"""Ctrl-C in the `pspc` executable: one line on stderr and exit status 130, at any moment, even while the modules
are still loading. Used by the entry point (`_entry.py`) and the command group (`cli.py`). Part of the core layer.

The executable ends an interrupted run with ``os._exit`` after flushing the standard streams. A plain
``sys.exit(130)`` was not reliable: on a loaded machine about 1 interrupt in 30 ended the process by SIGINT
(status -2) after the message, although the KeyboardInterrupt had been caught (CPython 3.11 keeps an
"unhandled KeyboardInterrupt" flag of its own and acts on it at exit). CI caught this.
Called in-process (``cli.main([...])``), pspc raises ``Interrupted``, a SystemExit with code 130, instead.
"""

from __future__ import annotations

import os
import sys
from types import FrameType
from typing import NoReturn

EXIT_INTERRUPTED = 130
_pending = False  # a Ctrl-C has arrived (set by the executable's SIGINT handler)


class Interrupted(SystemExit):
    """Raised by the command group after printing the interruption message: exit status 130."""

    def __init__(self) -> None:
        super().__init__(EXIT_INTERRUPTED)


def on_sigint(signum: int, frame: FrameType | None) -> None:
    """The executable's SIGINT handler: remember the Ctrl-C, then raise KeyboardInterrupt as Python's own does."""
    global _pending
    _pending = True
    raise KeyboardInterrupt


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if a Ctrl-C arrived but its exception was lost. A module's initialisation code
    can swallow it (C code that clears a failed call's exception), so call this after loading modules."""
    if _pending:
        raise KeyboardInterrupt


def write_interrupted() -> None:
    """The one-line interruption message on stderr."""
    try:
        from .diagnostics import interrupted

        message = interrupted()
    except (Exception, KeyboardInterrupt):  # interrupted while numpy loaded: a half-made module cannot load again
        message = "pspc: interrupted"
    try:
        if sys.stderr is not None:
            sys.stderr.write(message + "\n")
    except (OSError, ValueError):
        pass


def exit_now() -> NoReturn:
    """Flush the standard streams and end the process with status 130."""
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(EXIT_INTERRUPTED)
