"""The tool registry: typed functions that are the one source of the prompt's tool section and
the grammar (`prompt.tool_section`, `grammar.build_grammar`).

A tool declares its own rules, so adding one touches one file:

    reg = Registry()

    @reg.tool(progress=lambda offer: "get_time" not in offer.called)
    def get_time(session, zone: Annotated[str, Spec("time zone", "text", max_len=10)] = "UTC") -> dict:
        '''Wall-clock time in a zone.'''

- `needs`: a required map_id/path_id parameter means "only offered once such an id exists"
  (the paper's feedforward rule), derived from the signature.
- `progress(offer)`: with the guard on, the tool is offered only while this returns True.
- `ends_task`: calling it ends the instruction; `reaches_goal`: its result's `arrived` says the
  robot reached the goal it was sent to.
- `hidden`: result keys the model is not shown (file paths, quaternions): every token of an
  observation is evaluated on the CPU and stays in the context for the rest of the task.

Parameter kinds (`Spec.kind`):
  number / integer     a decimal literal, range-checked against `minimum`/`maximum`
  text                 free text without '<' (bounded length)
  object               a name or alias of an object of the loaded scene (enumerated live)
  goal                 an object name/alias, or "x, y" in metres
  map_id / path_id     an id created earlier in this session (enumerated live)
  robot_id             the simulator's robot id (only 1 exists)
"""
from __future__ import annotations

import inspect
import typing
from dataclasses import dataclass
from typing import Any, Callable

from llmnav_local.errors import ToolError

NO_DEFAULT = inspect.Parameter.empty
ID_KINDS = ("map_id", "path_id")  # ids the session creates; a tool needing one waits for it


@dataclass(frozen=True)
class Spec:
    """What a parameter means to the model: description, kind, limits."""

    description: str
    kind: str = "text"
    minimum: float | None = None
    maximum: float | None = None
    max_len: int = 200  # for text


@dataclass(frozen=True)
class Param:
    name: str
    spec: Spec
    default: Any = NO_DEFAULT

    @property
    def required(self) -> bool:
        return self.default is NO_DEFAULT


@dataclass(frozen=True)
class Offer:
    """What a tool's `progress` rule sees when the grammar of the next turn is built."""

    session: Any
    called: tuple[str, ...]  # tool names called so far in the conversation, in order
    stated_goal: str | None = None  # the goal the model stated this turn ("goal" reasoning), if any
    since_goal: tuple[tuple[str, bool], ...] = ()  # (tool, succeeded) since the current goal was set
    finished: bool = False  # the agent stated that every goal of the instruction is reached


@dataclass(frozen=True)
class Tool:
    name: str
    description: str
    params: tuple[Param, ...]
    func: Callable[..., dict]
    needs: str | None = None  # "map_id"/"path_id": only offered once such an id exists
    ends_task: bool = False
    reaches_goal: bool = False
    progress: Callable[[Offer], bool] | None = None
    hidden: tuple[str, ...] = ()

    def observed(self, result: dict) -> dict:
        """What the model reads of a result."""
        return {k: v for k, v in result.items() if k not in self.hidden}

    def makes_progress(self, offer: Offer) -> bool:
        return self.progress is None or self.progress(offer)


class Registry:
    """Tools by name, in registration order."""

    def __init__(self):
        self.tools: dict[str, Tool] = {}

    def tool(self, func=None, *, ends_task: bool = False, reaches_goal: bool = False,
             progress: Callable[[Offer], bool] | None = None, hidden: tuple[str, ...] = ()):
        def register(f):
            params = _params(f)
            needs = next((p.spec.kind for p in params if p.spec.kind in ID_KINDS and p.required), None)
            doc = inspect.getdoc(f) or ""
            self.tools[f.__name__] = Tool(f.__name__, doc.split("\n\n")[0].replace("\n", " "), tuple(params),
                                          f, needs, ends_task, reaches_goal, progress, tuple(hidden))
            return f

        return register(func) if func is not None else register

    def call(self, session, name: str, args: dict) -> dict:
        """Run a registered tool with already-typed arguments; a failure raises ToolError."""
        if name not in self.tools:
            raise ToolError(f"unknown tool '{name}'; tools: {', '.join(self.tools)}")
        tool = self.tools[name]
        known = {p.name for p in tool.params}
        extra = set(args) - known
        if extra:
            raise ToolError(f"{name} has no parameter {', '.join(sorted(extra))}; "
                            f"parameters: {', '.join(sorted(known)) or 'none'}")
        missing = [p.name for p in tool.params if p.required and p.name not in args]
        if missing:
            raise ToolError(f"{name} needs {', '.join(missing)}")
        return tool.func(session, **args)

    def __iter__(self):
        return iter(self.tools.values())

    def __getitem__(self, name: str) -> Tool:
        return self.tools[name]

    def __contains__(self, name: str) -> bool:
        return name in self.tools


def _params(f) -> list[Param]:
    hints = typing.get_type_hints(f, include_extras=True)
    params = []
    for name, p in inspect.signature(f).parameters.items():
        if name == "session":
            continue
        meta = [m for m in getattr(hints.get(name), "__metadata__", ()) if isinstance(m, Spec)]
        if not meta:
            raise TypeError(f"{f.__name__}.{name}: annotate with Annotated[type, Spec(...)]")
        params.append(Param(name, meta[0], p.default))
    return params
