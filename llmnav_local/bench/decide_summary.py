"""Tables over recorded goal decisions (`bench decide`'s decisions.jsonl), and the precision of
what decides without the model.

    grouped_summary(rows)  ->  the test split grouped as docs/results.md reports it (kinds, never texts)
    rules_precision()      ->  per split: the cases decided with no model at all, and how many are right
"""
from __future__ import annotations

import json
from pathlib import Path

from llmnav_local.bench.decide import in_vocab_cases, judge, oov_cases, simulated_user
from llmnav_local.errors import UserError
from llmnav_local.llm.fakes import QueuedModel

GROUPS = [("in-vocabulary (object, alias, use)", lambda r: r["vocab"] == "in"),
          ("paraphrased need", lambda r: r["kind"] == "paraphrase"),
          ("synonym, typo", lambda r: r["kind"] in ("synonym", "typo")),
          ("fits two objects", lambda r: r["kind"] == "two"),
          ("negation", lambda r: r["kind"] == "negation"),
          ("absent (unrelated, related)", lambda r: r["kind"] in ("absent", "absent_related")),
          ("structure in other words (sequence, between, correction)",
           lambda r: r["kind"] in ("sequence", "between", "correction")),
          ("**all out-of-vocabulary**", lambda r: r["vocab"] == "out")]


def read_rows(path: Path) -> list[dict]:
    """Every row of a decisions.jsonl; a missing or unreadable file is a UserError."""
    try:
        with open(path, encoding="utf-8") as f:
            rows = [json.loads(line) for line in f if line.strip()]
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UserError(f"{path}: cannot read the decision rows ({getattr(exc, 'strerror', None) or exc})") from None
    if not rows:
        raise UserError(f"{path}: no decision rows in it")
    return rows


def grouped_summary(rows: list[dict]) -> str:
    """Per group of kinds and per model: success after at most one question, help rate, silent
    wrong; then per model the refusals, the empirical coverage and the pipeline's median cost."""
    models = sorted({r["model"] for r in rows}, key=lambda m: m.startswith("smol"))  # the embedded model last
    lines = ["| instructions | n | " + " | ".join(f"{m}: success ≤ 1 question, help rate, silent wrong"
                                                   for m in models) + " |",
             "|---|---|" + "---|" * len(models)]
    for name, member in GROUPS:
        cells, n = [], 0
        for m in models:
            g = [r if "success" in r else r | simulated_user(r) for r in rows if r["model"] == m and member(r)]
            n = len(g)
            if not g:
                cells.append("")
                continue
            ok = sum(r["success"] for r in g)
            cells.append(f"{ok}/{n} = {ok / n:.2f}, {sum(r['asked'] for r in g) / n:.2f}, "
                         f"{sum(r['silent_wrong'] for r in g) / n:.2f}")
        lines.append(f"| {name} | {n} | " + " | ".join(cells) + " |")
    for m in models:
        lines += ["", _model_line(m, [r for r in rows if r["model"] == m])]
    return "\n".join(lines)


def _model_line(model: str, g: list[dict]) -> str:
    present = [r for r in g if r["target"] != "none"]
    absent = [r for r in g if r["target"] == "none"]
    wrong = sum(r["wrong_refusal"] for r in present)
    refused = sum(bool(r["absent"]) or ("none" in (r.get("offered") or [])) for r in absent)
    cov = [r["covered"] for r in g if r.get("covered") is not None]
    secs = sorted(r["seconds"] for r in g if r["vocab"] == "out" and r.get("trace"))
    toks = sorted(r.get("tokens", 0) for r in g if r["vocab"] == "out" and r.get("trace"))
    median_s = f"{secs[len(secs) // 2]:.2f} s" if secs else "– s"
    median_t = toks[len(toks) // 2] if toks else "–"
    return (f"{model}: wrong refusals {wrong}/{len(present)}; absent refused or 'none' offered {refused}/{len(absent)}; "
            f"empirical coverage {sum(cov)}/{len(cov)} = {sum(cov) / max(len(cov), 1):.3f}; "
            f"OOV decisions through the pipeline {len(secs)}: median {median_s}, median tokens evaluated {median_t}")


def rules_precision(trials_dir: Path, splits: tuple[str, ...] = ("dev", "calibration")) -> str:
    """Every case of each split through the real chooser with a model that answers nothing: the
    cases decided anyway (by the rules and grounders alone), how many are right; then the wrong
    out-of-vocabulary ones, each decided by an agent of its own."""
    lines = []
    for split in splits:
        cases = oov_cases(split)
        if split == "dev":
            cases += in_vocab_cases("dev", ["kitchen", "living_room", "bedroom"], trials_dir=trials_dir)
        fired = right = 0
        wrong: dict[str, int] = {}
        agents: dict = {}
        for case in cases:
            agent = agents.get(case.scene) or agents.setdefault(case.scene, _modelless_agent(case.scene))
            ok, _ = _judged(agent, case)
            if ok is None:
                continue
            fired += 1
            right += ok
            if not ok:
                wrong[case.kind] = wrong.get(case.kind, 0) + 1
        lines.append(f"{split}: decided without the model {fired}, right {right} = {right / max(fired, 1):.3f}; "
                     f"wrong by kind {wrong}")
    for split in splits:
        for case in oov_cases(split):
            ok, stated = _judged(_modelless_agent(case.scene), case)
            if ok is False:
                lines.append(f"{split} {case.kind} {case.text!r} {case.target} -> {stated}")
    return "\n".join(lines)


class _Refuses(QueuedModel):
    """A model that can score but answers nothing: whatever needs it is not decided."""

    supports_scoring = True

    def score_options(self, prompt, options):
        raise LookupError

    def best_option(self, prompt, options):
        raise LookupError

    def complete(self, *args, **kwargs):
        raise LookupError


def _modelless_agent(scene: str):
    from llmnav_local.agent.config import AgentConfig
    from llmnav_local.agent.loop import Agent
    from llmnav_local.agent.session import Session
    from llmnav_local.robotics.scene import load_scene

    return Agent(_Refuses(), Session(load_scene(scene), None), AgentConfig(reasoning="goal", guard=True))


def _judged(agent, case) -> tuple[bool | None, str | None]:
    """(whether the chooser's first decision on the case is right, the goal it stated); (None,
    None) when the decision needed the model."""
    try:
        d = agent.chooser.first("P " + case.text, case.text, [], {"on_text": lambda t: None})
    except LookupError:
        return None, None
    return judge(case, d.stated, d.absent, agent.session.scene, d.plan), d.stated
