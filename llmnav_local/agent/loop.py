"""The closed loop: instruction -> model (grammar) -> one tool call -> simulator -> observation.

One short `while` over steps; every step is recorded. The model's mistakes (a call that does
not parse, a bad value, a failed tool) become observations the model reads and can fix; our
own bugs raise. History is append-only so llama.cpp reuses the KV cache of the unchanged prefix
(the system prompt is byte-identical every turn); when the context fills up, old observations
are blanked in one large chunk, not one by one, so the cache is rebuilt rarely.
"""
from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass, field
from typing import Callable

from llmnav_local.errors import ToolError
from llmnav_local.agent.config import AgentConfig
from llmnav_local.agent.grammar import (GOAL_PREFIX, GOAL_SUFFIX, POINT_WORD, TurnState, build_grammar,
                      goal_grammar, goal_words, point_grammar, stated_goal_value)
from llmnav_local.llm.base import Completion
from llmnav_local.agent.prompt import system_prompt
from llmnav_local.agent.navtools import registry as default_registry
from llmnav_local.agent.registry import Registry
from llmnav_local.agent.session import Session
from llmnav_local.agent.xmlcall import CallError, parse_turn

DROPPED = "[older result removed to save context]"
NUMBER = re.compile(r"[-+−]?\d+(?:\.\d+)?")
GRAMMAR_NUMBER = re.compile(r"-?[0-9]{1,3}(?:\.[0-9]{1,3})?")  # grammars/common.gbnf: number


@dataclass
class Step:
    index: int
    raw: str  # what the model wrote
    call: dict | None  # parsed call {tool, args, thinking}, None if it did not parse
    observation: str  # what the model reads next
    error: str | None  # the model's mistake or the tool's failure, if any
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cached_tokens: int = 0
    model_s: float = 0.0
    tool_s: float = 0.0


@dataclass
class RunResult:
    instruction: str
    steps: list[Step]
    stop: str  # "completed" | "step_limit" | "errors" | "context"
    result: str
    goals: list[dict] = field(default_factory=list)  # every goal the agent planned to
    drives: list[dict] = field(default_factory=list)

    @property
    def completed(self) -> bool:
        return self.stop == "completed"

    @property
    def tokens(self) -> int:
        return sum(s.prompt_tokens - s.cached_tokens + s.completion_tokens for s in self.steps)

    @property
    def model_s(self) -> float:
        return sum(s.model_s for s in self.steps)


Event = Callable[[str, object], None]  # ("text", str) ("call", dict) ("observation", str) ("error", str)


class Agent:
    def __init__(self, model, session: Session, config: AgentConfig | None = None,
                 reg: Registry | None = None):
        self.model = model
        self.session = session
        self.config = config or AgentConfig()
        self.reg = reg or default_registry
        self.system = system_prompt(session.scene, self.config.reasoning, self.reg)
        self.messages: list[dict] = [{"role": "system", "content": self.system}]
        self.state = TurnState()
        self.goal: str | None = None  # "goal" mode: the goal stated for the current instruction
        self.instruction = ""

    def run(self, instruction: str, on_event: Event | None = None) -> RunResult:
        """Carry out one instruction; the conversation continues across calls (chat)."""
        emit = on_event or (lambda kind, data: None)
        cfg = self.config
        session = self.session
        session.done, session.result = False, ""
        self.goal = None
        self.instruction = instruction
        self.messages.append({"role": "user", "content": instruction})
        steps: list[Step] = []
        errors_in_a_row = 0
        stop = "step_limit"
        goals0, drives0 = len(session.goals), len(session.drives)
        for index in range(cfg.max_steps):
            prompt = self._prompt()
            if prompt is None:
                stop = "context"
                break
            t0 = time.perf_counter()
            out = self._generate(prompt, index, emit)
            model_s = time.perf_counter() - t0
            raw = out.text
            self.messages.append({"role": "assistant", "content": raw})
            call, error, ended, t1 = None, None, False, time.perf_counter()
            try:
                parsed = parse_turn(raw, self.reg)
                call = parsed.as_dict()
                emit("call", call)
                self.state.called.append(parsed.tool)
                tool = self.reg[parsed.tool]
                result = self.reg.call(session, parsed.tool, parsed.args)
                ended = tool.ends_task
                if tool.reaches_goal and result.get("arrived"):
                    self.goal = None  # a multi-goal instruction may go on to its next goal
                observation = f"Result of {parsed.tool}: " + _compact(result, cfg.observation_chars)
            except CallError as exc:
                error = str(exc)
                observation = f"Error: {error}. Write one valid tool call."
            except ToolError as exc:
                error = str(exc)
                observation = f"Error from {call['tool']}: {error}. Fix the parameter and call again."
            tool_s = time.perf_counter() - t1
            emit("error" if error else "observation", observation)
            steps.append(Step(index, raw, call, observation, error, out.prompt_tokens, out.completion_tokens,
                              out.cached_tokens, model_s, tool_s))
            errors_in_a_row = errors_in_a_row + 1 if error else 0
            self.messages.append({"role": "user", "content": observation})
            if ended or session.done:
                stop = "completed"
                break
            if errors_in_a_row >= cfg.max_consecutive_errors:
                stop = "errors"
                break
        return RunResult(instruction, steps, stop, session.result, session.goals[goals0:],
                         [{k: v for k, v in d.items() if k != "trajectory"} for d in session.drives[drives0:]])

    def _generate(self, prompt: str, index: int, emit: Event) -> Completion:
        """One turn of model output. In "goal" mode it has two phases: the model first completes
        "<thinking>Goal: the " with a goal (constrained to the scene's objects or coordinates), then
        writes the call with a grammar in which a goal parameter can only repeat that goal.
        """
        cfg, session = self.config, self.session
        kw = dict(max_tokens=cfg.max_tokens, temperature=cfg.temperature, seed=cfg.seed + index,
                  on_text=lambda t: emit("text", t))
        if not cfg.grammar:
            return self.model.complete(prompt, None, **kw)
        if cfg.reasoning != "goal":
            grammar = build_grammar(session, self.state, reasoning=cfg.reasoning, guard=cfg.guard, reg=self.reg)
            return self.model.complete(prompt, grammar, **kw)
        first = Completion.empty()
        if self.goal is None:  # decided once per instruction, again after each arrival
            first = self._decide_goal(prompt, kw)
            self.goal = first.text
        thinking = GOAL_PREFIX + self.goal + GOAL_SUFFIX
        if not first.text:
            emit("text", thinking)
        grammar = build_grammar(session, self.state, reasoning="off", guard=cfg.guard, reg=self.reg,
                                stated_goal=stated_goal_value(self.goal))
        second = self.model.complete(prompt + thinking, grammar, **kw)
        return Completion(thinking + second.text, first.prompt_tokens + second.prompt_tokens,
                          first.completion_tokens + second.completion_tokens,
                          first.cached_tokens + second.cached_tokens, first.seconds + second.seconds,
                          second.stop_reason)

    def _decide_goal(self, prompt: str, kw: dict) -> Completion:
        """Complete "<thinking>Goal: the " with an object word or "point x, y".

        A scoring model ranks every object word by full log-likelihood (SayCan-style) against
        "point "; greedy over the goal grammar otherwise. Example: options ["fridge.", "sink.",
        ..., "point "], best "fridge." -> stated "fridge". With the guard, a point is a candidate
        only when the instruction has two numbers, and they are copied, not written.
        """
        emit = kw["on_text"]
        emit(GOAL_PREFIX)
        quiet = dict(kw, on_text=None)
        head = prompt + GOAL_PREFIX
        if self.config.rank_goals and getattr(self.model, "supports_scoring", False):
            words = goal_words(self.session)
            copied = instruction_point(self.instruction) if self.config.guard else None
            point = copied is not None or not self.config.guard
            options = [w + GOAL_SUFFIX[0] for w in words] + [POINT_WORD] * point
            t0 = time.perf_counter()
            best, _ = self.model.best_option(head, options)
            seconds = time.perf_counter() - t0
            if best < len(words) or copied:
                stated = words[best] if best < len(words) else POINT_WORD + copied
                emit(stated + GOAL_SUFFIX)
                return Completion(text=stated, seconds=seconds)
            out = self.model.complete(head + POINT_WORD, point_grammar(), **quiet)
            stated = POINT_WORD + (out.text[: -len(GOAL_SUFFIX)] if out.text.endswith(GOAL_SUFFIX) else out.text.strip())
            emit(stated + GOAL_SUFFIX)
            return Completion(stated, out.prompt_tokens, out.completion_tokens, out.cached_tokens,
                              out.seconds + seconds, out.stop_reason)
        out = self.model.complete(head, goal_grammar(self.session), **quiet)
        stated = out.text[: -len(GOAL_SUFFIX)] if out.text.endswith(GOAL_SUFFIX) else out.text.strip()
        emit(stated + GOAL_SUFFIX)
        return Completion(stated, out.prompt_tokens, out.completion_tokens, out.cached_tokens, out.seconds,
                          out.stop_reason)

    def _prompt(self) -> str | None:
        """The chat prompt, trimming old observations in one chunk when it would not fit."""
        budget = self.model.n_ctx - self.config.max_tokens
        prompt = self.model.format_chat(self.messages)
        if self.model.count_tokens(prompt) <= budget:
            return prompt
        # blank the older half of the observations (never the system prompt or the instruction)
        obs = [k for k, m in enumerate(self.messages) if m["role"] == "user" and m["content"].startswith(("Result", "Error"))]
        for k in obs[: max(1, len(obs) // 2)]:
            self.messages[k] = {"role": "user", "content": DROPPED}
        prompt = self.model.format_chat(self.messages)
        return prompt if self.model.count_tokens(prompt) <= budget else None


def instruction_point(instruction: str) -> str | None:
    """The first two numbers of an instruction, as written, as a goal's coordinates
    ("x=-0.4 y=2.73" -> "-0.4, 2.73"); None when it has fewer than two, or one does not fit the
    grammar's number rule."""
    nums = [n.replace("\u2212", "-").lstrip("+") for n in NUMBER.findall(instruction)[:2]]
    if len(nums) < 2 or not all(GRAMMAR_NUMBER.fullmatch(n) for n in nums):
        return None
    return f"{nums[0]}, {nums[1]}"


def _compact(result: dict, limit: int) -> str:
    text = json.dumps(result, separators=(", ", ": "), ensure_ascii=False)
    return text if len(text) <= limit else text[: limit - 20] + " ... (cut)"
