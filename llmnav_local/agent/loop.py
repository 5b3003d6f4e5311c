"""The closed loop: instruction -> model (grammar) -> one tool call -> simulator -> observation.

One short `while` over steps; every step is recorded. The model's mistakes (a call that does
not parse, a bad value, a failed tool) become observations the model reads and can fix; our
own bugs raise. History is append-only so llama.cpp reuses the KV cache of the unchanged prefix
(the system prompt is byte-identical every turn); when the context fills up, old observations
are blanked in one large chunk, not one by one, so the cache is rebuilt rarely.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Callable

from llmnav_local.errors import ModelError, ToolError
from llmnav_local.agent.config import AgentConfig
from llmnav_local.agent.goals import GoalChooser
from llmnav_local.agent.grammar import (FINISHED, GOAL_PREFIX, GOAL_SUFFIX, TurnState, build_grammar, offered_tools,
                                        stated_goal_value)
from llmnav_local.llm.base import Completion
from llmnav_local.agent.prompt import shared_part, system_prompt
from llmnav_local.agent.navtools import registry as default_registry
from llmnav_local.agent.registry import Registry
from llmnav_local.agent.session import Session
from llmnav_local.agent.xmlcall import CallError, parse_turn

DROPPED = "[older result removed to save context]"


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
    forced_tokens: int = 0  # of completion_tokens, those the grammar forced (no model call)


@dataclass
class RunResult:
    instruction: str
    steps: list[Step]
    stop: str  # "completed" | "step_limit" | "errors" | "context"
    result: str
    goals: list[dict] = field(default_factory=list)  # every goal the agent planned to
    drives: list[dict] = field(default_factory=list)
    arrived: bool = False  # every goal of the instruction was driven to and reached
    prime: dict | None = None  # the model's shared-prefix warm-up in this run (see LlamaModel.prime)
    # every ranked goal decision: {"stated", "candidates": [[candidate, score], ...], "unsure", "absent"},
    # and every goal grounded by its use ("use": the use said; no candidates: the model was not asked)
    decisions: list[dict] = field(default_factory=list)
    # what each goal decision cost: {"turn", "stated", "calls", "options", "scored", "tokens", "decodes",
    # "seconds" (the decision's wall time), "scoring_s"} (the model's ScoringCost over the decision)
    decision_costs: list[dict] = field(default_factory=list)

    @property
    def absent(self) -> bool:
        """The instruction's object is not in the room: the agent said so and drove nowhere."""
        return self.stop == "absent"

    @property
    def unsure(self) -> tuple[str, str] | None:
        """The two goals the model found close, when its first decision was close."""
        for d in self.decisions:
            if d.get("unsure"):
                return tuple(d["unsure"])
        return None

    @property
    def offered(self) -> list[str] | None:
        """The first decision's set, when it held several candidates (objects, then "none")."""
        for d in self.decisions:
            if d.get("offered"):
                return list(d["offered"])
        return None

    @property
    def completed(self) -> bool:
        return self.stop == "completed"

    @property
    def tokens(self) -> int:
        return sum(s.prompt_tokens - s.cached_tokens + s.completion_tokens for s in self.steps)

    @property
    def model_s(self) -> float:
        return sum(s.model_s for s in self.steps)


Event = Callable[[str, object], None]  # ("text", str) ("call", dict) ("observation", str) ("error", str) ("step", Step)


class Agent:
    def __init__(self, model, session: Session, config: AgentConfig | None = None,
                 reg: Registry | None = None, ask: Callable[[str, list[str]], str | None] | None = None,
                 calibration=None):
        self.model = model
        self.session = session
        self.config = config or AgentConfig()
        self.reg = reg or default_registry
        self.system = system_prompt(session.scene, self.config.reasoning, self.reg)
        self.messages: list[dict] = [{"role": "system", "content": self.system}]
        self.state = TurnState()
        self.goal: str | None = None  # "goal" mode: the goal stated now (FINISHED: all goals reached)
        self.goal_prefix = GOAL_PREFIX  # and the thinking text before it ("<thinking>First goal: the ")
        self.later_prefix: str | None = None  # the prefix from the next turn on, when it changes
        self.reached: list[str] = []  # goals of the current instruction the robot arrived at
        self.offered: list[str] | None = None  # the tools this turn's grammar offers
        self.chooser = GoalChooser(model, session, self.config.guard, self.config.rank_goals,
                                  calibration=calibration, prior=1.0 if self.config.calibrate_needs else 0.0)
        self.instruction = ""
        self.prime_info: dict | None = None
        self.decisions: list[dict] = []
        # chat: asks the person which of the offered goals was meant ("The sofa or the armchair?")
        # and returns their answer as typed (None: no answer); agent.answers reads it
        self.ask = ask
        self.refused: str | None = None  # the absent-object message of this instruction
        self.unsure_stop: list[str] | None = None  # stopped, unsure between these (nobody to ask)
        self.asked_s = 0.0  # of this turn, the seconds spent waiting for a person's answer
        self.decision_costs: list[dict] = []

    def run(self, instruction: str, on_event: Event | None = None) -> RunResult:
        """Carry out one instruction. In a chat the world carries over from the previous ones; their
        turns stay in the model's context only with `keep_history`."""
        emit = on_event or (lambda kind, data: None)
        cfg, session = self.config, self.session
        self._begin(instruction)
        steps: list[Step] = []
        errors_in_a_row = 0
        if self._prompt() is None:  # before any model work (llama.cpp aborts on a prompt beyond n_ctx)
            raise self._context_error()
        primed = self._prime()
        stop = "step_limit"
        for index in range(cfg.max_steps):
            prompt = self._prompt()
            if prompt is None:
                if index == 0:  # the instruction itself does not fit: nothing can be done, say so
                    raise self._context_error()
                stop = "context"
                break
            t0 = time.perf_counter()
            self.asked_s = 0.0
            out = self._generate(prompt, index, emit)
            model_s = time.perf_counter() - t0 - self.asked_s  # a person's answer is not model time
            if self.refused is not None:  # nothing here is what the user named, or unsure: say so, drive nowhere
                emit("observation", self.refused)
                steps.append(Step(index, out.text, None, self.refused, None, out.prompt_tokens, out.completion_tokens,
                                  out.cached_tokens, model_s, 0.0, out.forced_tokens))
                emit("step", steps[-1])
                session.result, stop = self.refused, "unsure" if self.unsure_stop else "absent"
                break
            self.messages.append({"role": "assistant", "content": out.text})
            call, error, ended, observation, tool_s = self._act(out.text, emit)
            steps.append(Step(index, out.text, call, observation, error, out.prompt_tokens, out.completion_tokens,
                              out.cached_tokens, model_s, tool_s, out.forced_tokens))
            emit("step", steps[-1])  # the whole step, for a live view (a bag takes them all at the end)
            errors_in_a_row = errors_in_a_row + 1 if error else 0
            self.messages.append({"role": "user", "content": observation})
            if ended or session.done:
                stop = "completed"
                break
            if errors_in_a_row >= cfg.max_consecutive_errors:
                stop = "errors"
                break
        return self._result(instruction, steps, stop, primed)

    def _begin(self, instruction: str) -> None:
        """A new instruction: the goal state cleared, the turns of earlier ones dropped unless kept."""
        self.session.begin_instruction()
        if not self.config.keep_history and len(self.messages) > 1:
            self.messages, self.state = self.messages[:1], TurnState()  # the system prompt's KV state is kept
        self.state.new_goal()
        self.goal, self.reached = None, []
        self.decisions, self.refused, self.decision_costs, self.unsure_stop = [], None, [], None
        self.instruction = instruction
        self.messages.append({"role": "user", "content": instruction})

    def _act(self, raw: str, emit: Event) -> tuple[dict | None, str | None, bool, str, float]:
        """The model's turn carried out: (call, error, ended the task, observation, tool seconds).
        A malformed call or a tool's refusal becomes an observation the model reads."""
        call, error, ended, t1 = None, None, False, time.perf_counter()
        try:
            parsed = parse_turn(raw, self.reg)
            call = parsed.as_dict()
            emit("call", call)
            self.state.record(parsed.tool)
            tool = self.reg[parsed.tool]
            if self.offered is not None and parsed.tool not in self.offered:
                raise ToolError(f"{parsed.tool} cannot make progress now; possible: {', '.join(self.offered)}")
            result = self.reg.call(self.session, parsed.tool, parsed.args)
            ended = tool.ends_task
            if tool.reaches_goal and result.get("arrived") and self.goal not in (None, FINISHED):
                self.reached.append(self._goal_name(self.goal))
                self.goal = None  # the next turn decides: another goal, or all goals reached
            observation = f"Result of {parsed.tool}: " + _compact(tool.observed(result), self.config.observation_chars)
        except CallError as exc:
            error = str(exc)
            observation = f"Error: {error}. Write one valid tool call."
        except ToolError as exc:
            self.state.failed[-1] = True
            error = str(exc)
            observation = f"Error from {call['tool']}: {error}. Fix the parameter and call again."
        tool_s = time.perf_counter() - t1
        emit("error" if error else "observation", observation)
        return call, error, ended, observation, tool_s

    def _result(self, instruction: str, steps: list[Step], stop: str, primed: dict | None) -> RunResult:
        session = self.session
        if stop not in ("completed", "absent", "unsure"):
            session.result = f"Stopped ({stop.replace('_', ' ')}) before completing. {session.report()}"
        goals, drives = session.since_instruction()
        if primed is not None and steps:  # the warm-up is model time of the first turn
            steps[0].model_s += primed["seconds"]
        return RunResult(instruction, steps, stop, session.result, goals,
                         [{k: v for k, v in d.items() if k != "trajectory"} for d in drives], session.arrived(),
                         primed, list(self.decisions), list(self.decision_costs))

    def decide_goal(self, instruction: str) -> tuple:
        """The first goal decision of an instruction alone, exactly as `run` makes it (the same
        prompt, chooser and warm KV state), without driving: (Decision, cost). The cost holds the
        model's tokens and seconds over the decision, and `prime_s` for a first warm-up."""
        self.messages = self.messages[:1] + [{"role": "user", "content": instruction}]
        self.instruction = instruction
        self.session.begin_instruction()
        prompt = self._prompt()
        if prompt is None:
            raise self._context_error()
        primed = self._prime()
        kw = dict(max_tokens=self.config.max_tokens, temperature=0.0, seed=self.config.seed, on_text=lambda t: None)
        cost = getattr(self.model, "cost", None)
        before, t0 = (cost.snapshot() if cost is not None else None), time.perf_counter()
        decision = self.chooser.first(prompt, instruction, [], kw)
        spent = cost.since(before) if cost is not None else {}
        spent["scoring_s"] = spent.pop("seconds", 0.0)
        spent["seconds"] = round(time.perf_counter() - t0, 4)
        spent["prime_s"] = round(primed["seconds"], 3) if primed else 0.0
        return decision, spent

    def _prime(self) -> dict | None:
        """Once per agent: a model that can (`prime`) puts the system prompt's KV state in place,
        from its disk cache when an earlier process saved it; the part before the room is a cache
        level of its own, so a room never seen costs only its own tokens."""
        prime = getattr(self.model, "prime", None)
        if self.prime_info is not None or prime is None:
            return None
        self.prime_info = prime(self.messages[:1], shared=shared_part(self.system))
        return self.prime_info

    def _generate(self, prompt: str, index: int, emit: Event) -> Completion:
        """One turn of model output. In "goal" mode it has two phases: the model first completes
        "<thinking>Goal: the " with a goal (constrained to the scene's objects or coordinates), then
        writes the call with a grammar in which a goal parameter can only repeat that goal.
        """
        cfg, session = self.config, self.session
        kw = dict(max_tokens=cfg.max_tokens, temperature=cfg.temperature, seed=cfg.seed + index,
                  on_text=lambda t: emit("text", t))
        self.offered = None  # without a grammar (a replay), every registered tool may run
        if not cfg.grammar:
            return self.model.complete(prompt, None, **kw)
        if cfg.reasoning != "goal":
            self.offered = [t.name for t in offered_tools(self.reg, session, self.state, cfg.guard)]
            grammar = build_grammar(session, self.state, reasoning=cfg.reasoning, guard=cfg.guard, reg=self.reg)
            return self.model.complete(prompt, grammar, **kw)
        first = Completion.empty()
        if self.goal is None:  # decided at the start of an instruction, again after each arrival
            decide = self.chooser.next_or_finish if self.reached else self.chooser.first
            cost = getattr(self.model, "cost", None)
            before, t0 = (cost.snapshot() if cost is not None else None), time.perf_counter()
            decision = decide(prompt, self.instruction, self.reached, kw)
            spent = cost.since(before) if cost is not None else {}
            spent["scoring_s"] = spent.pop("seconds", 0.0)
            self.decision_costs.append({"turn": index, "stated": decision.stated, **spent,
                                        "seconds": round(time.perf_counter() - t0, 4)})
            first = decision.completion
            decision = self._resolve(decision, prompt)
            if decision.candidates is not None or decision.trace is not None:
                self.decisions.append(decision_record(decision))
            if self.unsure_stop:
                self.refused = self.chooser.lang.lead("unsure_stop", options=_or_list(self.unsure_stop))
                return first.then(Completion.empty(), text=decision.prefix + "</thinking>")
            if decision.absent:
                objects = ", ".join(o.name for o in session.scene.objects)
                self.refused = self.chooser.lang.lead("absent", instruction=self.instruction, objects=objects)
                return first.then(Completion.empty(), text=decision.prefix + "</thinking>")
            self.goal, self.goal_prefix = decision.stated or FINISHED, decision.prefix
            self.later_prefix = decision.later
            self.state.new_goal(finished=decision.stated is None)
            if decision.stated is None:
                first = Completion.empty().then(first, text="")
        finished = self.goal == FINISHED
        thinking = f"<thinking>{FINISHED}</thinking>\n" if finished else self.goal_prefix + self.goal + GOAL_SUFFIX
        if self.later_prefix is not None:  # the need lead is said once; later turns state the goal only
            self.goal_prefix, self.later_prefix = self.later_prefix, None
        if not first.text:
            emit("text", thinking)
        stated = None if finished else stated_goal_value(self.goal)
        self.offered = [t.name for t in offered_tools(self.reg, session, self.state, cfg.guard, stated)]
        grammar = build_grammar(session, self.state, reasoning="off", guard=cfg.guard, reg=self.reg,
                                stated_goal=stated)
        second = self.model.complete(prompt + thinking, grammar, **kw)
        return first.then(second, text=thinking + second.text)

    def _resolve(self, decision, prompt: str):
        """A decision whose set holds several candidates: ask (chat), stop as unsure (`unsure =
        "stop"`), or keep the likeliest (`"guess"`, said to be unsure)."""
        if not decision.offered or self.reached:
            return decision
        if self.ask is not None:
            from llmnav_local.agent.answers import read_answer

            question = self.chooser.lang.lead("ask", options=_or_list(decision.offered))
            t0 = time.perf_counter()
            said = self.ask(question[:1].upper() + question[1:], list(decision.offered))
            self.asked_s += time.perf_counter() - t0
            choice = (read_answer(said, decision.offered, self.session.scene, self.chooser, prompt, self.session.home)
                      if said else None)
            if choice is not None and choice not in decision.offered and choice != "none":
                # a new goal named in the answer: the person's word, no longer unsure
                return self.chooser.answer(_with_offered(decision, choice), choice)
            return self.chooser.answer(decision, choice)
        if self.config.unsure == "stop":
            self.unsure_stop = list(decision.offered)
        return decision

    def _goal_name(self, stated: str) -> str:
        """What `reached` records: the object's name for an object goal, else the stated text."""
        obj = self.session.scene.find(stated)
        return obj.name if obj is not None else stated

    def _context_error(self) -> ModelError:
        """The error for an instruction whose prompt does not fit the context; the instruction is
        taken back out of the conversation so a chat can go on with the next one."""
        need = self.model.count_tokens(self.model.format_chat(self.messages))
        if self.messages and self.messages[-1]["role"] == "user":
            self.messages.pop()
        n_ctx, answer = self.model.n_ctx, self.config.max_tokens
        return ModelError(f"the prompt needs {need} tokens, the context holds {n_ctx} "
                          f"({max(0, n_ctx - answer)} once {answer} are kept for the answer); "
                          "shorten the instruction or raise n_ctx")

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


def decision_record(d) -> dict:
    """A goal decision as the run's record keeps it: the stated goal, the set, the trace."""
    rec = {"stated": d.stated, "absent": d.absent, "unsure": list(d.unsure) if d.unsure else None,
           "offered": d.offered, "candidates": [[c, v] for c, v in d.candidates or ()]}
    for key in ("interpretation", "use", "kind_of", "plan", "trace"):
        if getattr(d, key) is not None:
            rec[key] = getattr(d, key)
    return rec


def _or_list(options: list[str]) -> str:
    """"the sofa or the armchair"; "the sofa, the armchair or is it not here?" with "none"."""
    objs = [f"the {o}" for o in options if o != "none"]
    said = objs[0] if len(objs) == 1 else ", ".join(objs[:-1]) + " or " + objs[-1]
    return said + (" or is it not here" if "none" in options else "")


def _with_offered(decision, choice: str):
    from dataclasses import replace

    return replace(decision, offered=list(decision.offered) + [choice])


def _compact(result: dict, limit: int) -> str:
    text = json.dumps(result, separators=(", ", ": "), ensure_ascii=False)
    return text if len(text) <= limit else text[: limit - 20] + " ... (cut)"
