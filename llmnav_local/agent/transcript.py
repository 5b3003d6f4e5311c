"""Transcripts: a run saved as JSONL (a header, one line per step, a result line), for replay and tests."""
from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from llmnav_local.agent.config import AgentConfig
from llmnav_local.agent.loop import RunResult
from llmnav_local.errors import UserError
from llmnav_local.llm.fakes import ReplayModel


def save_transcript(path: str | Path, result: RunResult, *, scene: str, model: str, config: AgentConfig) -> Path:
    """JSONL: a header line, one line per step, a result line."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", encoding="utf-8") as f:
        f.write(json.dumps({"type": "header", "instruction": result.instruction, "scene": scene,
                            "model": model, "config": asdict(config)}) + "\n")
        for st in result.steps:
            f.write(json.dumps({"type": "step", **asdict(st)}, ensure_ascii=False) + "\n")
        f.write(json.dumps({"type": "result", "stop": result.stop, "result": result.result,
                            "goals": result.goals, "drives": result.drives}) + "\n")
    return path


def load_transcript(path: str | Path) -> tuple[dict, list[dict], dict]:
    """(header, steps, result) of a saved transcript; a bad file is a clear error."""
    header, steps, result = None, [], None
    try:
        for n, line in enumerate(Path(path).read_text(encoding="utf-8").splitlines(), 1):
            if not line.strip():
                continue
            rec = json.loads(line)
            if not isinstance(rec, dict):
                raise ValueError(f"line {n}: not a JSON object")
            kind = rec.get("type")
            if kind == "header":
                header = rec
            elif kind == "step":
                steps.append(rec)
            elif kind == "result":
                result = rec
            else:
                raise ValueError(f"line {n}: unknown record type {kind!r}")
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: not a transcript: {exc}") from None
    if header is None:
        raise UserError(f"{path}: not a transcript: no header line")
    for i, st in enumerate(steps):
        if not isinstance(st.get("raw"), str):
            raise UserError(f"{path}: not a transcript: step {i} has no raw output")
    return header, steps, result or {}


def replay_model(path: str | Path) -> tuple[ReplayModel, dict]:
    """A model that replays a transcript's raw outputs, and the transcript's header."""
    header, steps, _ = load_transcript(path)
    return ReplayModel.of_outputs([s["raw"] for s in steps], name=f"replay:{header.get('model', '?')}"), header
