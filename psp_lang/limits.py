"""Limits that several stages share (a stage's own limits stand beside its code, named in the README).

Part of the core layer: imports nothing.
"""

MAX_SAMPLES = 100_000_000  # Monte Carlo samples per query: about a minute of sampling for a small program
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1  # ints are 64-bit machine integers, as in C
INT_LIMIT = 2**63  # integers read from JSON (parameters, graphs) must be smaller than this in magnitude
MAX_UNROLL_CEILING = 100_000_000  # the most --max-unroll may raise the unroll limit to (about 50 GB of IR)

#: how long a query's certified bound may refine (seconds): the API's default, for planners ...
DEFAULT_BUDGET = 1.0
#: ... and the CLI's, for a person waiting on one answer
CLI_BUDGET = 5.0
#: refinement stops once upper - lower is below this
DEFAULT_TOLERANCE = 1e-4
