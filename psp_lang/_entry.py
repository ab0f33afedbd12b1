"""The `pspc` executable's entry point. Ctrl-C at any moment, even while the modules are still loading, prints
one line and exits with status 130. It sits above the command line (`cli.py`), which it loads.

The executable ends an interrupted run with ``os._exit`` after flushing the standard streams. A plain
``sys.exit(130)`` was not reliable: on a loaded machine about 1 interrupt in 30 ended the process by SIGINT
(status -2) after the message, although the KeyboardInterrupt had been caught (CPython 3.11 keeps an
"unhandled KeyboardInterrupt" flag of its own and acts on it at exit). CI caught this.
Called in-process (``cli.main([...])``), pspc raises ``Interrupted``, a SystemExit with code 130, instead.
"""

from __future__ import annotations

import os
import signal
import sys
from types import FrameType
from typing import NoReturn

EXIT_INTERRUPTED = 130
_pending = False  # a Ctrl-C has arrived (set by the executable's SIGINT handler)


class Interrupted(SystemExit):
    """Raised by the command group after printing the interruption message: exit status 130."""

    def __init__(self) -> None:
        super().__init__(EXIT_INTERRUPTED)


def main() -> None:
    """`pspc`: the click command group, with Ctrl-C handled once for every command."""
    try:
        signal.signal(signal.SIGINT, _on_sigint)
        from .cli import main as cli_main

        raise_if_interrupted()
        cli_main(prog_name="pspc")
    except Interrupted:
        _exit_now()
    except KeyboardInterrupt:  # before the command group runs: while the modules load or the arguments parse
        write_interrupted()
        _exit_now()


def _on_sigint(signum: int, frame: FrameType | None) -> None:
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


def _exit_now() -> NoReturn:
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(EXIT_INTERRUPTED)
