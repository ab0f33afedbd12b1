"""The front end: .psp source text -> AST (``parse``) -> unrolled, typed IR (``elaborate``).

May import ``psp_lang.ir`` and the core modules (source, diagnostics, values); never ``inference``.
"""
