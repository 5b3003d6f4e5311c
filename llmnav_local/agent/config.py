"""The agent's settings, built from one models.toml entry (`agent_config`), the single source."""
from __future__ import annotations

from dataclasses import dataclass

import math

from llmnav_local.errors import UserError
from llmnav_local.llm.config import REASONING_MODES, ModelSpec

MAX_TEMPERATURE = 5.0
# the allowed range of each whole-number setting (a command-line flag or a transcript's config)
INT_RANGES = {"max_steps": (1, 1000), "max_tokens": (1, 32768), "seed": (0, 2**31 - 1),
              "max_consecutive_errors": (1, 1000), "observation_chars": (100, 1_000_000)}

_DEFAULTS = ModelSpec(name="")
UNSURE_POLICIES = ("guess", "stop")  # the built-in defaults of a models.toml entry


@dataclass
class AgentConfig:
    reasoning: str = _DEFAULTS.reasoning  # "off" | "free" | "goal" (see grammar.py)
    guard: bool = _DEFAULTS.guard  # leave out calls that cannot make progress
    grammar: bool = True  # constrain output with the generated GBNF
    max_steps: int = _DEFAULTS.max_steps
    max_tokens: int = _DEFAULTS.max_tokens  # per turn
    temperature: float = _DEFAULTS.temperature
    seed: int = 0
    rank_goals: bool = True  # "goal" mode: pick the stated goal by full-sequence likelihood
    # an instruction naming nothing of the room: rank its meaning among the objects by PMI against
    # a content-free instruction, not by likelihood alone (agent/goal/terms.py; chosen on
    # the out-of-vocabulary dev set, docs/results.md, "Understanding what people say")
    calibrate_needs: bool = True
    max_consecutive_errors: int = 4
    observation_chars: int = 1500  # longer tool results are cut
    # False: each instruction of a chat starts from the system prompt; what carries over is the
    # world (the robot's pose, the maps and paths the tools made), not the previous turns' text,
    # which a small model reads as evidence about the new goal (and which costs evaluation)
    keep_history: bool = False
    # a goal decision whose calibrated set holds several candidates, with nobody to ask: "guess"
    # drives the likeliest and says it was unsure; "stop" drives nowhere and says what it was
    # unsure between (`run` without --best-guess)
    unsure: str = "guess"

    def __post_init__(self):
        if self.unsure not in UNSURE_POLICIES:
            raise UserError(f"unsure must be one of {', '.join(UNSURE_POLICIES)}, got {self.unsure!r}")
        if self.reasoning not in REASONING_MODES:
            raise UserError(f"reasoning must be one of {', '.join(REASONING_MODES)}, got {self.reasoning!r}")
        for name in ("guard", "grammar", "rank_goals", "calibrate_needs", "keep_history"):
            if not isinstance(getattr(self, name), bool):
                raise UserError(f"{name} must be true or false, got {getattr(self, name)!r}")
        for name, (lo, hi) in INT_RANGES.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise UserError(f"{name} must be a whole number in [{lo}, {hi}], got {value!r}")
        t = self.temperature
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or not 0 <= t <= MAX_TEMPERATURE:
            raise UserError(f"temperature must be a number in [0, {MAX_TEMPERATURE:g}], got {t!r}")


def agent_config(spec: ModelSpec, **overrides) -> AgentConfig:
    """The agent settings of a model entry; an override that is not None wins (a command-line flag)."""
    values = dict(reasoning=spec.reasoning, guard=spec.guard, max_tokens=spec.max_tokens,
                  max_steps=spec.max_steps, temperature=spec.temperature)
    values.update({k: v for k, v in overrides.items() if v is not None})
    return AgentConfig(**values)
