"""pspc: Probabilistic Safety Programs compiled to graphical models, with certified safety bounds.

    import psp_lang
    prog = psp_lang.load("examples/avoid_obstacle_any.psp")
    result = prog.query(params, threshold=0.95)
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"
__all__ = ["load", "Program", "QueryResult", "BatchResult", "CompileError", "batch", "__version__"]


def __getattr__(name: str) -> Any:
    # lazy, so that `pspc --help` and the language server start without importing scipy
    if name in ("load", "Program", "QueryResult", "BatchResult"):
        from . import api

        return getattr(api, name)
    if name == "batch":
        from .batch import batch

        return batch
    if name == "CompileError":
        from .diagnostics import CompileError

        return CompileError
    raise AttributeError(name)
