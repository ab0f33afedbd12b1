"""Inference: IR + parameter values -> a query plan (``plan``, per input shape, held by ``query.QueryPlan``)
-> a certified interval on Pr(True) (``bounds``, the orchestrator, and one module per method: ``exact``,
``planar``, ``hunter``, ``grid``) and a Monte Carlo estimate (``sampling``).

May import ``psp_lang.ir`` and the core modules; never ``frontend``.
"""
