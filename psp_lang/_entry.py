"""The `pspc` executable's entry point: the command group (`cli.py`), loaded under a SIGINT handler so that
Ctrl-C at any moment is one line and exit status 130 (see `interrupt.py`)."""

from __future__ import annotations

import signal

from .interrupt import Interrupted, exit_now, on_sigint, raise_if_interrupted, write_interrupted


def main() -> None:
    """`pspc`: the click command group, with Ctrl-C handled once for every command."""
    try:
        signal.signal(signal.SIGINT, on_sigint)
        from .cli import main as cli_main

        raise_if_interrupted()
        cli_main(prog_name="pspc")
    except Interrupted:
        exit_now()
    except KeyboardInterrupt:  # before the command group runs: while the modules load or the arguments parse
        write_interrupted()
        exit_now()
