"""Running a deeply recursive stage: a program unrolled over thousands of steps gives formulas nested
thousands of levels deep (``ok = (ok || d) && x < t[i]``), which the bound engine walks recursively.

``run_deep`` runs a function in a thread with a large stack and a high recursion limit, so such programs
are bounded instead of failing with a RecursionError (or overflowing the C stack). Part of the core layer.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")

DEEP_RECURSION = 400_000  # frames: ~30 per level of a formula's nesting leaves room for ~10,000 levels
DEEP_STACK = 512 * 2**20  # bytes of the worker thread's stack (reserved, committed only as used)
_lock = threading.Lock()


def run_deep(fn: Callable[[], T]) -> T:
    """fn() in a thread with a DEEP_STACK stack, the recursion limit raised to DEEP_RECURSION meanwhile;
    its result returned and its exception (a RecursionError included) raised in the caller."""
    out: list[T] = []
    err: list[BaseException] = []

    def work() -> None:
        try:
            out.append(fn())
        except BaseException as e:  # noqa: BLE001 - re-raised in the caller's thread
            err.append(e)

    with _lock:  # the stack size and the recursion limit are process-wide settings
        old_stack, old_limit = threading.stack_size(), sys.getrecursionlimit()
        sys.setrecursionlimit(max(old_limit, DEEP_RECURSION))  # before the thread starts: it takes the limit then
        threading.stack_size(DEEP_STACK)
        try:
            t = threading.Thread(target=work, name="pspc-deep")
            t.start()
        finally:
            threading.stack_size(old_stack)
        try:
            t.join()
        finally:
            sys.setrecursionlimit(old_limit)
    if err:
        raise err[0]
    return out[0]
