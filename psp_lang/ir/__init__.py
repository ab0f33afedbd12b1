"""The IR: a straight-line SSA program over draws and parameters (``program``), and its factor-graph
JSON/DOT form (``factor_graph``, schema in ``factor_graph.schema.json``).

May import only the core modules (source, diagnostics, values).
"""
