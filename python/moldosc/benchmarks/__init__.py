"""Benchmarks of moldosc's integrators against the peers a user would pick."""

from moldosc.benchmarks.runner import BenchResult, BenchRow, run_bench

__all__ = ["BenchResult", "BenchRow", "run_bench"]
