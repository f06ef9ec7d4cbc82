"""The benchmark suites of `dflog bench`, each measured side by side with its named baseline.

They live with the command line rather than in `analysis/` or `recorders/` because a benchmark
may need both sides (a build benchmark simulates its recording first), and data flows one way
between them.
"""
