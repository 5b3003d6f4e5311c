"""Benchmark support: an independent shortest-path reference and the navigation metrics."""
