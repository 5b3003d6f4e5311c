"""The conventional method on the agent's own targets: the same start, the same ground-truth goal(s).

    .venv/bin/python scripts/agent_vs_conventional.py results/bench-agent-v6/records.jsonl \
        [--model qwen2.5-coder-1.5b] [--planner robust] [--out runs/agent_vs_conventional.jsonl]

For each agent record it drives the record's truth from the record's start with `Navigator.go`
(the bench's conventional method, leg by leg for a multi-goal task), judged by the same success
rule, and prints SR of both by family: how far the language part costs the robot below a
planner that is told the goal. The conventional records are written to --out (JSONL), one per
agent record, so the table can be checked.
"""
from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

from llmnav_local.bench.instructions import Task
from llmnav_local.bench.records import read_records
from llmnav_local.bench.trial import Job, TrialRunner, record_key


def task_of(rec: dict) -> Task:
    """The Task an agent record was run on, rebuilt from the record's own fields."""
    return Task(id=rec["id"], scene=rec["scene"], family=rec["family"], kind=rec["kind"],
                instruction=rec["instruction"], start_index=-1, start=tuple(rec["start"]),
                goals=rec["truth"], goal_xy=tuple(rec["target"]), reachable=rec["reachable"],
                shortest_m=rec["shortest_m"], trial=rec.get("trial"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("records", type=Path)
    ap.add_argument("--model", default=None, help="only this model's agent records")
    ap.add_argument("--planner", default="robust")
    ap.add_argument("--out", type=Path, default=Path("runs/agent_vs_conventional.jsonl"))
    a = ap.parse_args()
    agent = [r for r in read_records(a.records, repair=False).values() if r["method"] == "agent" and (a.model is None or r["model"] == a.model)]
    if not agent:
        raise SystemExit(f"no agent records in {a.records}" + (f" for model {a.model}" if a.model else ""))
    runner = TrialRunner(planner=a.planner)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    table: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0, 0])  # (model, family) -> agent, conv, n
    try:
        with a.out.open("w", encoding="utf-8") as fh:
            for k, rec in enumerate(agent, 1):
                task = task_of(rec)
                conv = runner.run(Job(record_key("conventional", None, task.id), "conventional", None, task))
                fh.write(json.dumps(conv) + "\n")
                cell = table[(rec["model"], rec["family"])]
                cell[0] += bool(rec["success"])
                cell[1] += bool(conv["success"])
                cell[2] += 1
                print(f"\r{k}/{len(agent)}", end="", flush=True)
    finally:
        runner.close()
    print()
    print("| model | family | n | agent SR | conventional SR, same targets | gap [points] |")
    print("|---|---|---|---|---|---|")
    for model in sorted({m for m, _ in table}):
        tot = [0, 0, 0]
        for (m, fam), (s_a, s_c, n) in sorted(table.items()):
            if m != model:
                continue
            tot = [tot[0] + s_a, tot[1] + s_c, tot[2] + n]
            print(f"| {m} | {fam} | {n} | {100 * s_a / n:.1f} % | {100 * s_c / n:.1f} % | {100 * (s_c - s_a) / n:.1f} |")
        s_a, s_c, n = tot
        print(f"| {model} | **all** | {n} | {100 * s_a / n:.1f} % | {100 * s_c / n:.1f} % | {100 * (s_c - s_a) / n:.1f} |")


if __name__ == "__main__":
    main()
