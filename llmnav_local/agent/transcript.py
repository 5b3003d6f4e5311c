"""Transcripts: a run saved as JSONL (a header, one line per step, a result line), for replay and tests."""
from __future__ import annotations

import json
from dataclasses import asdict, fields
from pathlib import Path

from llmnav_local.agent.config import AgentConfig
from llmnav_local.agent.loop import RunResult
from llmnav_local.errors import UserError
from llmnav_local.robotics.scene import SCENE_NAME_RE
from llmnav_local.llm.fakes import ReplayModel


def transcript_header(result: RunResult, *, scene: str, model: str, config: AgentConfig) -> dict:
    """What a replay needs besides the model's outputs: the instruction, the scene, the model, the settings."""
    return instruction_header(result.instruction, scene=scene, model=model, config=config)


def instruction_header(instruction: str, *, scene: str, model: str, config: AgentConfig) -> dict:
    """The transcript's header as it is known before the run (a live view shows it at the start)."""
    return {"instruction": instruction, "scene": scene, "model": model, "config": asdict(config)}


def save_transcript(path: str | Path, result: RunResult, *, scene: str, model: str, config: AgentConfig) -> Path:
    """JSONL: a header line, one line per step, a result line."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", encoding="utf-8") as f:
        f.write(json.dumps({"type": "header", **transcript_header(result, scene=scene, model=model,
                                                                  config=config)}) + "\n")
        for st in result.steps:
            f.write(json.dumps({"type": "step", **asdict(st)}, ensure_ascii=False) + "\n")
        f.write(json.dumps({"type": "result", "stop": result.stop, "result": result.result,
                            **({"offered": result.offered} if result.offered else {}),
                            "goals": result.goals, "drives": result.drives,
                            "decisions": result.decisions}) + "\n")
    return path


MAX_TRANSCRIPT_BYTES = 64_000_000  # a real transcript is a few kB a step


def load_transcript(path: str | Path) -> tuple[dict, list[dict], dict]:
    """(header, steps, result) of a saved transcript; a bad file is a clear error."""
    header, steps, result = None, [], None
    try:
        with Path(path).open("rb") as f:
            data = f.read(MAX_TRANSCRIPT_BYTES + 1)
        if len(data) > MAX_TRANSCRIPT_BYTES:
            raise ValueError(f"larger than {MAX_TRANSCRIPT_BYTES:,} bytes")
        for n, line in enumerate(data.decode("utf-8").splitlines(), 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except RecursionError:
                raise ValueError(f"line {n}: JSON nested too deeply") from None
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
    check_header(header, path)
    return header, steps, result or {}


CONFIG_KEYS = tuple(f.name for f in fields(AgentConfig))


def check_header(header: dict, path: str | Path = "<transcript>") -> None:
    """A header names an instruction, a scene by name (never a path), a model, and an AgentConfig's fields."""
    where = f"{path}: transcript header"
    for key in ("instruction", "scene"):
        if key not in header:
            raise UserError(f"{where} has no '{key}'")
        if not isinstance(header[key], str) or not header[key].strip():
            raise UserError(f"{where}: '{key}' must be a non-empty string, got {header[key]!r}")
    if not SCENE_NAME_RE.match(header["scene"]):
        raise UserError(f"{where}: 'scene' must be a scene name ([a-z0-9_]+, not a path), got {header['scene']!r}")
    if not isinstance(header.get("model", ""), str):
        raise UserError(f"{where}: 'model' must be a string, got {header['model']!r}")
    config = header.get("config", {})
    if not isinstance(config, dict):
        raise UserError(f"{where}: 'config' must be a JSON object, got {config!r}")
    unknown = [k for k in config if k not in CONFIG_KEYS]
    if unknown:
        raise UserError(f"{where}: unknown config key {unknown[0]!r} (known: {', '.join(CONFIG_KEYS)})")
    try:
        AgentConfig(**config)
    except UserError as exc:
        raise UserError(f"{where}: config: {exc}") from None


def replay_model(path: str | Path) -> tuple[ReplayModel, dict]:
    """A model that replays a transcript's raw outputs, and the transcript's header."""
    header, steps, _ = load_transcript(path)
    if not steps:
        raise UserError(f"{path}: the transcript has no steps to replay")
    return ReplayModel.of_outputs([s["raw"] for s in steps], name=f"replay:{header.get('model', '?')}"), header


def replay_models(path: str | Path) -> list[tuple[ReplayModel, dict]]:
    """A model and a header per instruction of a transcript (one) or of a ROS 2 bag (a folder or
    its `.mcap`, as `run`, `chat`, `demo` and `replay` write it: one or more)."""
    from llmnav_local.viz.bag import INSTALL_HINT, bag_file, bag_support, read_agent_runs

    mcap = bag_file(path)
    if mcap is None:
        if Path(path).is_dir():
            raise UserError(f"{path}: not a transcript: a folder, and not a ROS 2 bag (no .mcap file in it)")
        return [replay_model(path)]
    if not bag_support():
        raise UserError(f"{path} is a ROS 2 bag; reading it needs {INSTALL_HINT}")
    try:
        runs = read_agent_runs(mcap)
    except Exception as exc:  # noqa: BLE001 - any damage to the file (mcap, CDR, JSON) is the same answer
        raise UserError(f"{mcap}: not a readable ROS 2 bag of a run ({type(exc).__name__}: {exc})") from None
    if not runs:
        raise UserError(f"{mcap}: the bag holds no agent steps (/agent/steps); only bags of `run`, `chat`, "
                        "`demo` and `replay` can be replayed")
    out = []
    for header, steps in runs:
        check_header(header, mcap)
        raws = [s.get("raw") if isinstance(s, dict) else None for s in steps]
        if not raws or not all(isinstance(r, str) for r in raws):
            raise UserError(f"{mcap}: instruction {header.get('instruction')!r} has no steps with raw output to replay")
        out.append((ReplayModel.of_outputs(raws, name=f"replay:{header.get('model', '?')}"), header))
    return out
