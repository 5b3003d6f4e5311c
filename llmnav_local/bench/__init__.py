"""Benchmark harness: seeded trials, instruction families, a resumable runner, the report.

trials (starts, targets) -> instructions (tasks with ground truth) -> runner (records.jsonl)
-> metrics (summarize) -> report (Tables 1 and 2). `reference` is the independent shortest-path
planner behind SPL; `cli/bench.py` adds `llmnav-local bench`.
"""
