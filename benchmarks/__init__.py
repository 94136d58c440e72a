"""MCPM allocation benchmarks.

Suites of ``mcpm bench``: :mod:`benchmarks.paper` (``paper`` and ``growth``),
:mod:`benchmarks.coupling` and :mod:`benchmarks.robustness`; helpers shared by them in
:mod:`benchmarks.common`. Standalone scripts (``python -m benchmarks.<name>``):
:mod:`~benchmarks.bench_dynamics`, :mod:`~benchmarks.bench_pso`,
:mod:`~benchmarks.bench_trajectory_lp`. Every suite writes into ``--out DIR``, by default
``./mcpm-bench/<suite>`` in the current directory; ``benchmarks/results/`` holds one committed
run of each study.
"""
