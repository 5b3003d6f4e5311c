"""Parse one model turn (optional <thinking> + one XML tool call) with a hardened lxml parser.

The grammar already makes the output well-formed; this parser is the second line of defence
(and the only one for a model run without a grammar): no entities, no DTD, no network, a size
limit, and every problem becomes a `CallError` whose message tells the model what to fix.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

from lxml import etree

from llmnav_local.errors import ToolError
from llmnav_local.agent.navtools import registry as default_registry
from llmnav_local.agent.registry import Registry

MAX_CALL_BYTES = 8192
_THINK_RE = re.compile(r"^\s*<thinking>(.*?)</thinking>\s*", re.S)
_PARSER = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
                          huge_tree=False, remove_comments=True, remove_pis=True)


class CallError(ToolError):
    """The model's output is not a valid call of a registered tool."""


@dataclass
class ParsedCall:
    tool: str
    args: dict
    thinking: str = ""

    def as_dict(self) -> dict:
        return {"tool": self.tool, "args": self.args, "thinking": self.thinking}


def parse_turn(text: str, reg: Registry | None = None) -> ParsedCall:
    reg = reg or default_registry
    if not isinstance(text, str):
        raise CallError(f"a tool call is text, got {type(text).__name__}")
    try:
        size = len(text.encode("utf-8"))
    except UnicodeEncodeError:  # a lone surrogate: no UTF-8 (and no XML) for it
        raise CallError("the output holds an invalid character (a lone UTF-16 surrogate); write plain text") from None
    if size > MAX_CALL_BYTES:
        raise CallError(f"output longer than {MAX_CALL_BYTES} bytes; write one short tool call")
    thinking = ""
    m = _THINK_RE.match(text)
    if m:
        thinking = m.group(1).strip()
        text = text[m.end():]
    text = text.strip()
    if not text.startswith("<"):
        raise CallError("no tool call found; answer with exactly one XML tool call such as "
                        "<get_husky_position>\n</get_husky_position>")
    if "<!" in text:
        raise CallError("DOCTYPE, entity and CDATA declarations are not allowed in a tool call")
    try:
        root = etree.fromstring(text.encode("utf-8"), _PARSER)
    except etree.XMLSyntaxError as exc:
        raise CallError(f"the tool call is not well-formed XML ({exc.msg}); write one tool call, "
                        "its parameters as child tags") from None
    name = root.tag
    if name not in reg:
        raise CallError(f"unknown tool <{name}>; tools: {', '.join(reg.tools)}")
    tool = reg[name]
    params = {p.name: p for p in tool.params}
    args = {}
    for child in root:
        if not isinstance(child.tag, str):
            continue
        if child.tag not in params:
            raise CallError(f"<{name}> has no parameter <{child.tag}>; parameters: "
                            f"{', '.join(params) or 'none'}")
        if child.tag in args:
            raise CallError(f"parameter <{child.tag}> given twice")
        if len(child):
            raise CallError(f"<{child.tag}> must hold a plain value, not nested tags")
        args[child.tag] = _convert(name, params[child.tag], (child.text or "").strip())
    missing = [p for p in params.values() if p.required and p.name not in args]
    if missing:
        raise CallError(f"<{name}> needs " + ", ".join(f"<{p.name}> ({p.spec.description})" for p in missing))
    return ParsedCall(name, args, thinking)


def _convert(tool: str, p, raw: str):
    kind = p.spec.kind
    if not raw:
        raise CallError(f"<{p.name}> of <{tool}> is empty; give {p.spec.description}")
    if kind in ("number", "integer", "robot_id"):
        try:
            value = float(raw)
        except ValueError:
            raise CallError(f"<{p.name}> must be a number, got {raw!r}") from None
        if not math.isfinite(value):
            raise CallError(f"<{p.name}> must be a finite number, got {raw!r}")
        if kind != "number":
            if value != int(value):
                raise CallError(f"<{p.name}> must be a whole number, got {raw!r}")
            value = int(value)
        lo, hi = p.spec.minimum, p.spec.maximum
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise CallError(f"<{p.name}> must be between {lo} and {hi}, got {raw}")
        return value
    if kind == "text" and len(raw) > p.spec.max_len:
        raise CallError(f"<{p.name}> is longer than {p.spec.max_len} characters")
    return raw
