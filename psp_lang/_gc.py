"""Pausing the cyclic garbage collector while a stage allocates many small acyclic objects.

Unrolling builds hundreds of thousands of nodes and dicts; CPython's collector
would otherwise traverse them again and again (it roughly doubled compile time
at T = 10,000). Nothing built here forms reference cycles that need it. On leaving, what was built is
moved to the oldest generation, so it is not traversed by the next young collections either.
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
        # the objects made meanwhile join the oldest generation at once (freeze, then unfreeze, moves every
        # tracked object there in O(1)): else the next young collection traverses all of them (0.1-0.3 s at
        # T = 10,000), and promotes them to be traversed again. A cycle among them is still collected by
        # the next full collection; only the timing of collections changes. (Not when the application froze
        # objects itself, e.g. before forking: unfreezing would undo that.)
        if gc.get_freeze_count() == 0:
            gc.freeze()
            gc.unfreeze()
        if was_enabled:
            gc.enable()
