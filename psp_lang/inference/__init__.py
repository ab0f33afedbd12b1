"""Inference: IR + parameter values -> a query plan (``plan``) -> a certified interval on Pr(True)
(``bounds`` and its methods) and a Monte Carlo estimate (``sampling``).

May import ``psp_lang.ir`` and the core modules; never ``frontend``.
"""
