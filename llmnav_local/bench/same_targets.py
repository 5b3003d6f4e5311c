"""`bench same-targets`: the conventional method on the agent's own trials (the same start, the
same ground-truth goal or goals), to show what the language part costs the robot below a planner
that is told the goal.

For each agent record it drives the record's truth from the record's start with `Navigator.go`
(the bench's conventional method, leg by leg for a multi-goal task), judged by the same success
rule; SR of both by model and family.
"""
from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Callable

from llmnav_local.bench.instructions import Task
from llmnav_local.bench.records import read_records
from llmnav_local.bench.run_trial import Job, TrialRunner, record_key
from llmnav_local.errors import UserError


def task_of(rec: dict) -> Task:
    """The Task an agent record was run on, rebuilt from the record's own fields."""
    return Task(id=rec["id"], scene=rec["scene"], family=rec["family"], kind=rec["kind"],
                instruction=rec["instruction"], start_index=-1, start=tuple(rec["start"]),
                goals=rec["truth"], goal_xy=tuple(rec["target"]), reachable=rec["reachable"],
                shortest_m=rec["shortest_m"], trial=rec.get("trial"))


def same_targets(records: Path, out: Path, model: str | None = None, planner: str = "robust",
                 progress: Callable[[int, int], None] | None = None) -> str:
    """Drive every agent record's targets conventionally; write those records to `out` (JSONL, one
    per agent record) and return the table (markdown)."""
    agent = [r for r in read_records(Path(records), repair=False).values()
             if r["method"] == "agent" and (model is None or r["model"] == model)]
    if not agent:
        raise UserError(f"no agent records in {records}" + (f" for model {model}" if model else ""))
    runner = TrialRunner(planner=planner)
    out.parent.mkdir(parents=True, exist_ok=True)
    table: dict[tuple[str, str], list[int]] = defaultdict(lambda: [0, 0, 0])  # (model, family) -> agent, conv, n
    try:
        with out.open("w", encoding="utf-8") as fh:
            for k, rec in enumerate(agent, 1):
                task = task_of(rec)
                conv = runner.run(Job(record_key("conventional", None, task.id), "conventional", None, task))
                fh.write(json.dumps(conv) + "\n")
                cell = table[(rec["model"], rec["family"])]
                cell[0] += bool(rec["success"])
                cell[1] += bool(conv["success"])
                cell[2] += 1
                if progress is not None:
                    progress(k, len(agent))
    finally:
        runner.close()
    return gap_table(table)


def gap_table(table: dict[tuple[str, str], list[int]]) -> str:
    lines = ["| model | family | n | agent SR | conventional SR, same targets | gap [points] |", "|---|---|---|---|---|---|"]
    for model in sorted({m for m, _ in table}):
        tot = [0, 0, 0]
        for (m, fam), (s_a, s_c, n) in sorted(table.items()):
            if m != model:
                continue
            tot = [tot[0] + s_a, tot[1] + s_c, tot[2] + n]
            lines.append(f"| {m} | {fam} | {n} | {100 * s_a / n:.1f} % | {100 * s_c / n:.1f} % | {100 * (s_c - s_a) / n:.1f} |")
        s_a, s_c, n = tot
        lines.append(f"| {model} | **all** | {n} | {100 * s_a / n:.1f} % | {100 * s_c / n:.1f} % | "
                     f"{100 * (s_c - s_a) / n:.1f} |")
    return "\n".join(lines) + "\n"
