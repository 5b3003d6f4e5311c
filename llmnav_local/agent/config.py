"""The agent's settings, built from one models.toml entry (`agent_config`), the single source."""
from __future__ import annotations

from dataclasses import dataclass

from llmnav_local.llm.config import REASONING_MODES, ModelSpec

_DEFAULTS = ModelSpec(name="")  # the built-in defaults of a models.toml entry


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
    max_consecutive_errors: int = 4
    observation_chars: int = 1500  # longer tool results are cut

    def __post_init__(self):
        if self.reasoning not in REASONING_MODES:
            raise ValueError(f"reasoning must be one of {', '.join(REASONING_MODES)}")


def agent_config(spec: ModelSpec, **overrides) -> AgentConfig:
    """The agent settings of a model entry; an override that is not None wins (a command-line flag)."""
    values = dict(reasoning=spec.reasoning, guard=spec.guard, max_tokens=spec.max_tokens,
                  max_steps=spec.max_steps, temperature=spec.temperature)
    values.update({k: v for k, v in overrides.items() if v is not None})
    return AgentConfig(**values)
