"""MCPM allocation benchmarks (``mcpm bench paper``; ``python -m benchmarks.paper``)."""
