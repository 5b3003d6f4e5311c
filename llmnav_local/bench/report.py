"""Benchmark report: the paper's Tables 1 and 2 from trial records, as Markdown, CSV and PNG.

    write_report(records, "runs/bench/report")  ->  summary.md, table1.csv, table2.csv,
                                                     families.csv, sr_spl.png, trajectories_<scene>.png

Table 1: rows scene x method (conventional, and the agent with the first model), as the paper's
Table 1. Table 2: rows scene x model for the agent, as the paper's Table 2. Then SR and SU per
instruction family, the share of unreachable targets, and the paper's own numbers for comparison.
Success is the in-order rule (`metrics.record_success`): every goal reached in order, ending at
the last. Every row shows `distinct`, the number of distinct trials (`metrics.distinct_key`: the
simulator is deterministic, so records sharing one are copies). Table 1 has 95 % Wilson (rates)
and normal (means) intervals over records; Table 2 and the family table have 95 % cluster
bootstrap intervals over the distinct trials (`metrics.summarize(..., intervals="cluster")`).

`rebuild_report("runs/bench")` (`llmnav-local bench report`) writes the same report from the
records file alone, no simulator: the run's `bench.json` gives the job order the run reported in
and the unreachable shares over all generated point targets.
"""
from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path


from llmnav_local.fileio import write_atomic, writing
from llmnav_local.bench.records import MANIFEST_FILE, RECORDS_FILE, read_manifest, read_records, records_in
from llmnav_local.bench.metrics import (BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, SUCCESS_MARGIN_M, false_success,
                                        record_success, summarize)
from llmnav_local.bench.report_plots import group_by as _groups, method_label, plot_rates, plot_trajectories
from llmnav_local.errors import UserError

# The paper's Tables 1 and 2 (Results), verbatim. TL, NE in m; SR in %; PL, SPL, SU ratios.
PAPER_TABLE1 = [
    ("living_room", "Navigation", 5.19, 0.484, 78.5, 1.09, 0.926, None),
    ("living_room", "Nav(ours) DeepSeek-v3", 5.23, 0.461, 78.1, 1.06, 0.921, 0.95),
    ("kitchen", "Navigation", 4.13, 0.477, 80.3, 1.15, 0.925, None),
    ("kitchen", "Nav(ours) DeepSeek-v3", 4.12, 0.465, 80.1, 1.14, 0.925, 0.96),
    ("bedroom", "Navigation", 3.05, 0.479, 81.2, 1.25, 0.873, None),
    ("bedroom", "Nav(ours) DeepSeek-v3", 3.13, 0.484, 80.3, 1.27, 0.871, 0.96),
]
PAPER_TABLE2 = [
    ("living_room", "DeepSeek", 5.23, 0.461, 78.1, 1.06, 0.921, 0.95),
    ("living_room", "OpenAi", 5.34, 0.491, 75.5, 1.18, 0.912, 0.86),
    ("living_room", "Phi-4", 5.37, 0.488, 60.5, 1.24, 0.804, 0.66),
    ("kitchen", "DeepSeek", 4.12, 0.468, 80.1, 1.14, 0.925, 0.96),
    ("kitchen", "OpenAi", 4.11, 0.467, 76, 1.12, 0.93, 0.87),
    ("kitchen", "Phi-4", 4.25, 0.477, 61, 1.29, 0.812, 0.67),
    ("bedroom", "DeepSeek", 3.13, 0.484, 80.3, 1.27, 0.871, 0.96),
    ("bedroom", "OpenAi", 3.08, 0.465, 78, 1.2, 0.89, 0.88),
    ("bedroom", "Phi-4", 3.25, 0.487, 62, 1.3, 0.798, 0.65),
]
PAPER_UNREACHABLE = {"living_room": 18.3}  # % of random targets blocked by furniture (the paper)

# (key, header, decimals, show CI)
MAIN_COLUMNS = [("TL", "TL [m]", 2, True), ("NE", "NE [m]", 3, True), ("SR", "SR@0.5m [%]", 1, True),
                ("PL", "PL", 2, True), ("SPL", "SPL", 3, True), ("SU", "SU [%]", 1, True),
                ("OSR", "OSR [%]", 1, True), ("SR_reachable", "SR reachable [%]", 1, True),
                ("collisions", "collisions", 2, False), ("steps", "steps", 1, False),
                ("tokens", "tokens", 0, False), ("wall_s", "wall [s/trial]", 2, False)]
FAMILY_COLUMNS = [("SR", "SR@0.5m [%]", 1, True), ("SR_reachable", "SR reachable [%]", 1, True),
                  ("SU", "SU [%]", 1, True), ("NE", "NE [m]", 3, True), ("SPL", "SPL", 3, True),
                  ("steps", "steps", 1, False), ("wall_s", "wall [s/trial]", 2, False)]


INDEPENDENT_NOTE = ("Intervals here: Wilson (rates) and normal (means), which assume the n records are "
                    "independent trials; where `distinct` is well below n they are too narrow (Table 2 and "
                    "the family table account for it).")
CLUSTER_NOTE = (f"Intervals here: percentile cluster bootstrap ({BOOTSTRAP_RESAMPLES} resamples of the distinct "
                f"trials with replacement, each with all its records; seed {BOOTSTRAP_SEED}), which assumes the "
                "distinct trials are independent and the copies of one trial are one observation; a row with "
                "one distinct trial has none, and one whose distinct trials all agree has a zero-width interval.")


@dataclass
class Report:
    markdown: Path
    csv: list[Path] = field(default_factory=list)
    png: list[Path] = field(default_factory=list)
    table1: str = ""  # the Table-1 Markdown, for printing


def load_records(path: str | Path) -> list[dict]:
    return [json.loads(line) for line in Path(path).read_text(encoding="utf-8").splitlines() if line.strip()]


def _fmt(value, decimals: int) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{value:.{decimals}f}"


def _cell(s: dict, key: str, decimals: int, ci: bool) -> str:
    text = _fmt(s.get(key), decimals)
    lohi = s.get(f"{key}_ci")
    if ci and s.get(key) is not None and lohi and all(math.isfinite(v) for v in lohi):
        text += f" ({_fmt(lohi[0], decimals)}–{_fmt(lohi[1], decimals)})"
    return text


def _markdown(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _table(groups, names: list[str], columns, intervals: str = "independent") -> tuple[str, list[dict]]:
    """Markdown and CSV rows for summaries of `groups` (key tuple -> records)."""
    head = names + ["n", "distinct"] + [c[1] for c in columns]
    md_rows, csv_rows = [], []
    for key, recs in groups.items():
        s = summarize(recs, intervals=intervals)
        md_rows.append([*map(str, key), str(s["n"]), str(s["distinct"])]
                       + [_cell(s, k, d, ci) for k, _, d, ci in columns])
        row = dict(zip(names, key)) | {"n": s["n"], "distinct": s["distinct"]}
        for k, _, _, _ in columns:
            row[k] = s.get(k)
            lo, hi = s.get(f"{k}_ci") or (None, None)
            row[f"{k}_lo"], row[f"{k}_hi"] = lo, hi
        csv_rows.append(row)
    return _markdown(head, md_rows), csv_rows


def _write_csv(path: Path, rows: list[dict]) -> Path:
    with writing(path), path.open("w", newline="", encoding="utf-8") as f:
        if rows:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return path


def unreachable_shares(records) -> dict[str, float]:
    """Scene -> % of point-target trials whose target is unreachable (each trial counted once)."""
    seen: dict[str, dict[str, bool]] = {}
    for r in records:
        if r["kind"] == "coordinates":
            seen.setdefault(r["scene"], {})[r["id"]] = bool(r["reachable"])
    return {sc: 100.0 * sum(not v for v in d.values()) / len(d) for sc, d in seen.items() if d}


def _rescored(records) -> str:
    """The sentence on records from before `goals_reached` (their `success` used the last goal only)."""
    old = [r for r in records if "goals_reached" not in r]
    if not old:
        return ""
    changed = sum(bool(r.get("success")) != record_success(r) for r in old)
    return (f"{len(old)} records predate this rule (no `goals_reached`) and are re-scored from their stored "
            f"trajectory (every 5th control step); {changed} of them changed. ")


def _false_successes(records) -> str:
    """The sentence on claims of arrival the simulator does not confirm (agent records that carry the claim)."""
    checked = [r for r in records if false_success(r) is not None]
    if not checked:
        return ""
    bad = [r for r in checked if false_success(r)]
    said = sum(bool(r.get("unsure")) for r in bad)
    hedged = f" ({said} of them said the run was unsure between two goals)" if any("unsure" in r for r in checked) else ""
    return (f"False successes: {len(bad)} of {len(checked)} agent records claim arrival while the robot did not "
            f"reach the task's own target(s) within {SUCCESS_MARGIN_M:g} m{hedged}. ")


def write_report(records: list[dict], out: str | Path, title: str = "llmnav-local benchmark",
                 unreachable: dict[str, float] | None = None, records_path: Path | None = None) -> Report:
    """Write every table and picture into `out`. `unreachable`: scene -> share (0..1) of all the
    generated point targets (`BenchRun.unreachable_share`); else it is counted over `records`.
    `records_path`: the records file, where `records` are held without their trajectories
    (`records.slim_record`, as a running bench holds them): the pictures' few are read from it."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if not records:
        raise ValueError("write_report: no records")
    agent_models = list(dict.fromkeys(r["model"] for r in records if r["method"] == "agent"))
    first = agent_models[0] if agent_models else None
    t1_records = [r for r in records if r["method"] != "agent" or r["model"] == first]
    t1_md, t1_csv = _table(_groups(t1_records, lambda r: (r["scene"], method_label(r))), ["scene", "method"],
                           MAIN_COLUMNS)
    parts = [f"# {title}", "",
             f"{len(records)} trials. Success: the robot came within {SUCCESS_MARGIN_M:g} m of each goal in "
             f"order and ended within {SUCCESS_MARGIN_M:g} m of the last (one goal: the final position). "
             f"{_rescored(records)}{_false_successes(records)}Rates in %, 95 % intervals in parentheses. PL over successful trials; "
             "SPL as a fraction; SU only where an instruction was given; OSR is judged at the last goal. "
             "`distinct`: the distinct trials among the n (scene, start, goal points, goals driven to; "
             "the simulator is deterministic, so records sharing these are copies of one trial).", "",
             "## Table 1: scene x method", "", t1_md, "", INDEPENDENT_NOTE, ""]
    files = [_write_csv(out / "table1.csv", t1_csv)]
    if agent_models:
        agent = [r for r in records if r["method"] == "agent"]
        t2_md, t2_csv = _table(_groups(agent, lambda r: (r["scene"], r["model"])), ["scene", "model"], MAIN_COLUMNS,
                               intervals="cluster")
        parts += ["## Table 2: scene x model (agent)", "", t2_md, "", CLUSTER_NOTE, ""]
        files.append(_write_csv(out / "table2.csv", t2_csv))
    fam_md, fam_csv = _table(_groups(sorted(records, key=lambda r: (r["scene"], method_label(r), r["family"])),
                                     lambda r: (r["scene"], method_label(r), r["family"])),
                             ["scene", "method", "family"], FAMILY_COLUMNS, intervals="cluster")
    parts += ["## By instruction family", "",
              "The conventional method gets the ground-truth goal (no language); the agent gets the "
              "instruction. `coordinates` are the random point targets (the paper's setting). Every family "
              "here is in-vocabulary: its words come from the scene files (`aliases`, `uses`); instructions "
              "written without them are measured by `llmnav-local bench decide`.", "", fam_md, "",
              CLUSTER_NOTE, ""]
    files.append(_write_csv(out / "families.csv", fam_csv))
    parts += _unreachable_section(records, unreachable)
    parts += _paper_section()
    pngs = [plot_rates(records, out / "sr_spl.png")]
    pngs += plot_trajectories(records, out, records_path)
    parts += ["## Pictures", ""] + [f"![{p.stem}]({p.name})" for p in pngs] + [""]
    md = out / "summary.md"
    write_atomic(md, "\n".join(parts))
    return Report(md, files, pngs, t1_md)


def _unreachable_section(records, unreachable: dict[str, float] | None) -> list[str]:
    """The share of unreachable point targets per scene, beside the paper's."""
    if unreachable:
        shares, over = {sc: 100.0 * v for sc, v in unreachable.items()}, "all generated point trials"
    else:
        shares, over = unreachable_shares(records), "the point trials run here"
    if not shares:
        return []
    return ["## Unreachable targets", "",
            "Random point targets that are not a free point of the robot's configuration space "
            f"(inside or against furniture), as in the paper; share of {over}.", "",
            _markdown(["scene", "unreachable [%]", "paper [%]"],
                      [[sc, f"{v:.1f}", _fmt(PAPER_UNREACHABLE.get(sc), 1)] for sc, v in shares.items()]), ""]


def _paper_section() -> list[str]:
    paper_head = ["scene", "method", "TL [m]", "NE [m]", "SR [%]", "PL", "SPL", "SU (ratio)"]

    def fmt_row(row):
        return [row[0], row[1]] + [str(v) if v is not None else "–" for v in row[2:]]

    return ["## The paper's numbers (for comparison)", "",
            "Table 1 of the paper (DeepSeek-v3 through its API):", "",
            _markdown(paper_head, [fmt_row(r) for r in PAPER_TABLE1]), "",
            "Table 2 of the paper:", "", _markdown(paper_head, [fmt_row(r) for r in PAPER_TABLE2]), ""]


@dataclass
class Rebuilt:
    report: Report
    records_path: Path
    records: list[dict]  # reported, in the run's job order (file order without a manifest)
    manifest: bool  # the run's bench.json was there
    left_out: int = 0  # records in the file that the last command did not ask for


def records_path(source: str | Path) -> Path:
    """The records file of a bench --out folder (or the file itself); a UserError when there is none."""
    path = Path(source)
    if path.is_dir():
        path = records_in(path)
    if not path.is_file():
        raise UserError(f"{path}: no records file (give the bench's --out folder or its {RECORDS_FILE})")
    return path


def job_order(records: list[dict]) -> list[dict]:
    """Records of a run without its manifest, put back in the runner's job order (`runner.plan_jobs`):
    method, model, then scene-major trial order for the conventional method and rounds of
    AGENT_ROUND per scene and family for the agent. Methods, models, scenes and families rank by
    first appearance in the file; a trial's index is its id's number. Parallel workers write
    records in the order they finish; this order is what the run reported in."""
    from llmnav_local.bench.runner import AGENT_ROUND

    ranks: dict = {}

    def rank(kind, value):
        table = ranks.setdefault(kind, {})
        return table.setdefault(value, len(table))

    def index(r):
        tail = str(r.get("id", "")).rsplit("-", 1)[-1]
        return int(tail) if tail.isdigit() else 0

    keys = []
    for r in records:
        m, mo, sc, fam = rank("m", r["method"]), rank("mo", r.get("model")), rank("s", r["scene"]), rank("f", r.get("family"))
        k = index(r)
        keys.append((m, mo, k // AGENT_ROUND, sc, fam, k) if r["method"] == "agent" else (m, mo, 0, sc, 0, k))
    return [r for _, r in sorted(zip(keys, records), key=lambda t: t[0])]


def _saved_unreachable(folder: Path, records) -> dict[str, float] | None:
    """Without a manifest: the unreachable shares of the run's saved trial files (`trials/`), when
    every scene of the records has one; else None (counted over the records)."""
    from llmnav_local.bench.trialset import SceneTrials

    scenes = list(dict.fromkeys(r["scene"] for r in records))
    files = [folder / "trials" / f"trials_{sc}.json" for sc in scenes]
    if not scenes or not all(f.is_file() for f in files):
        return None
    return {sc: SceneTrials.load(f).unreachable_share for sc, f in zip(scenes, files)}


def rebuild_report(source: str | Path, out: str | Path | None = None) -> Rebuilt:
    """The run's report again, from its records alone (no simulation): `source` is the bench's
    --out folder or its records.jsonl; `out` defaults to `report/` next to the records.

    With the run's `bench.json` the records are those of the last command, in its job order, and
    the unreachable shares are over all its generated point targets: the report equals the run's.
    Without it: every record, in the job order `job_order` rebuilds, and the unreachable shares of the run's `trials/` files
    (over the point trials among the records when those are not there either).
    The records file is only read (a half-written last line is left out, not cut off)."""
    path = records_path(source)
    recs = read_records(path, repair=False)
    manifest = read_manifest(path.parent)
    if manifest is not None:
        records = [recs[k] for k in manifest["keys"] if k in recs]
        unreachable = {str(k): float(v) for k, v in manifest["unreachable_share"].items()}
    else:
        records, unreachable = job_order(list(recs.values())), _saved_unreachable(path.parent, recs.values())
    if not records:
        why = f"none of the trials its {MANIFEST_FILE} lists" if manifest is not None and recs else "no records"
        raise UserError(f"{path}: {why}; nothing to report")
    report = write_report(records, Path(out) if out is not None else path.parent / "report", unreachable=unreachable)
    return Rebuilt(report, path, records, manifest is not None, len(recs) - len(records))
