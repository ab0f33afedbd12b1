"""Pausing the cyclic garbage collector while a stage allocates many small acyclic objects.

Unrolling builds hundreds of thousands of nodes and dicts; CPython's collector
would otherwise traverse them again and again (it roughly doubled compile time
at T = 10,000). Nothing built here forms reference cycles that need it.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def paused() -> Iterator[None]:
    """Turn off the cyclic garbage collector for the duration of a with block, restoring it after."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
