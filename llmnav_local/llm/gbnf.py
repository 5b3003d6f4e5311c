"""Build and check GBNF grammars for llama.cpp, in pure Python (no llama_cpp import).

llama.cpp's grammar parser (`src/llama-grammar.cpp`) accepts some inputs that go wrong later
and reports others only as NULL, which llama-cpp-python 0.3.36 passes on until the process
segfaults. `validate_gbnf` catches those cases first, with the rule named:

- rule names outside ``[a-zA-Z0-9-]`` (an underscore ends the name, the parse fails, NULL);
- references to rules that are not defined, no ``root``, a rule defined twice (llama.cpp
  silently keeps the last one);
- ``{m,n}`` with n > 2000 (llama.cpp silently makes it unbounded) or m > n;
- unbounded ``*``, ``+`` or ``{m,}`` over anything that can match a whitespace-only string
  (``[ \\t\\n]*``, ``[^"]*``, ``ws*``, ``.+``): tiny models fill such runs with endless spaces
  until max_tokens; write ``{0,N}``;
- unterminated strings and character classes, unknown escapes.

Example::

    >>> b = GrammarBuilder()
    >>> b.add("root", literal("<goal>") + " name " + literal("</goal>"))
    'root'
    >>> b.add("name", alternatives(["dining table", "fridge"]))
    'name'
    >>> print(b.text(), end="")
    root ::= "<goal>" name "</goal>"
    name ::= "dining table" | "fridge"
"""
from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass, field
from typing import Iterable

from llmnav_local.llm.gbnf_syntax import (_RULE_NAME_RE, MAX_REPETITION, WHITESPACE, AnyChar, Alt, CharClass, GrammarError, Lit,
                                          Ref, Repeat, Rule, Seq, TokenRef, parse_gbnf)

__all__ = ["MAX_REPETITION", "GrammarBuilder", "GrammarError", "alternatives", "literal", "parse_gbnf",
           "rule_name", "validate_gbnf"]


# ---------------------------------------------------------------------------------------------
# Building


def literal(text: str) -> str:
    """GBNF string literal for `text`: ``literal('say "hi"')`` → ``"say \\"hi\\""``.

    Non-ASCII stays as UTF-8 (llama.cpp decodes it); control characters become escapes.
    """
    out = ['"']
    for ch in text:
        if ch == "\\":
            out.append("\\\\")
        elif ch == '"':
            out.append('\\"')
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\r":
            out.append("\\r")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\x{ord(ch):02X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def rule_name(text: str) -> str:
    """A rule name in llama.cpp's charset: ``rule_name("tv_stand")`` → ``"tv-stand"``.

    Accents are dropped (``café`` → ``cafe``), every other run of characters outside
    ``[a-zA-Z0-9-]`` becomes one ``-``. Different inputs can give the same name.
    """
    ascii_text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    name = re.sub(r"[^a-zA-Z0-9-]+", "-", ascii_text).strip("-")
    name = re.sub(r"-{2,}", "-", name)
    if not name:
        raise GrammarError(f"cannot make a rule name from {text!r}")
    return name


def alternatives(strings: Iterable[str]) -> str:
    """Rule body matching exactly one of `strings`: ``"a" | "b"``, duplicates dropped, order kept."""
    unique = list(dict.fromkeys(strings))
    if not unique:
        raise GrammarError("alternatives() needs at least one string")
    return " | ".join(literal(s) for s in unique)


@dataclass
class GrammarBuilder:
    """Collects ``name ::= body`` rules; `text()` puts ``root`` first, the rest in insertion order."""

    rules: dict[str, str] = field(default_factory=dict)

    def add(self, name: str, body: str) -> str:
        """Add a rule and return its name (for use in other bodies)."""
        if not _RULE_NAME_RE.match(name):
            raise GrammarError(
                f"rule name {name!r} has characters outside [a-zA-Z0-9-]; use rule_name()",
                rule=name,
            )
        if name in self.rules:
            raise GrammarError(f"rule {name!r} is defined twice", rule=name)
        self.rules[name] = body
        return name

    def __contains__(self, name: str) -> bool:
        return name in self.rules

    def text(self, validate: bool = True) -> str:
        """The grammar text, checked with `validate_gbnf` unless `validate` is False."""
        order = sorted(self.rules, key=lambda n: n != "root")  # stable: root first
        text = "".join(f"{name} ::= {self.rules[name]}\n" for name in order)
        if validate:
            validate_gbnf(text)
        return text


def validate_gbnf(text: str) -> None:
    """Raise GrammarError, naming the rule, if llama.cpp would reject or mis-read `text`."""
    rules = parse_gbnf(text)
    defined: dict[str, Rule] = {}
    for rule in rules:
        if rule.name in defined:
            raise GrammarError(
                f"rule {rule.name!r} is defined twice (lines {defined[rule.name].line} and {rule.line})",
                rule=rule.name,
                line=rule.line,
            )
        defined[rule.name] = rule
    if "root" not in defined:
        raise GrammarError("grammar has no 'root' rule")
    for rule in rules:
        for ref in _walk(rule.body, Ref):
            if ref.name not in defined:
                raise GrammarError(
                    f"rule {rule.name!r}, line {ref.line}: references undefined rule {ref.name!r}",
                    rule=rule.name,
                    line=ref.line,
                )
    for rule in rules:
        for node in _walk(rule.body, (Lit, CharClass)):
            # a required character no token can produce leaves llama.cpp with nothing to
            # sample; it then accepts a forbidden token and aborts the process
            if (isinstance(node, Lit) and "\x00" in node.text) or (
                isinstance(node, CharClass) and not node.producible()
            ):
                raise GrammarError(
                    f"rule {rule.name!r}: {render(node)} can never be produced (llama.cpp "
                    f"rejects NUL and a class must match some other character)",
                    rule=rule.name,
                )
    ws = _whitespace_facts(defined)
    for rule in rules:
        for rep in _walk(rule.body, Repeat):
            if rep.hi is None and ws.matches_blank(rep.item):
                raise GrammarError(
                    f"rule {rule.name!r}, line {rep.line}: unbounded {render(rep)} can match "
                    f"whitespace forever (tiny models emit endless spaces); bound it, e.g. "
                    f"{render(rep.item, nested=True)}{{{rep.lo},{max(rep.lo, 64)}}}",
                    rule=rule.name,
                    line=rep.line,
                )


def render(node, nested: bool = False) -> str:
    """GBNF text of a parsed node (normalised spacing), for messages."""
    if isinstance(node, Lit):
        return literal(node.text)
    if isinstance(node, CharClass):
        def esc(c: str) -> str:
            if c in "[]\\-":
                return "\\" + c
            if c in "\t\n\r":
                return {"\t": "\\t", "\n": "\\n", "\r": "\\r"}[c]
            return f"\\x{ord(c):02X}" if ord(c) < 0x20 or c in "^\x7f" else c
        body = "".join(esc(lo) if lo == hi else f"{esc(lo)}-{esc(hi)}" for lo, hi in node.ranges)
        return f"[{'^' if node.negated else ''}{body}]"
    if isinstance(node, AnyChar):
        return "."
    if isinstance(node, TokenRef):
        return node.text
    if isinstance(node, Ref):
        return node.name
    if isinstance(node, Repeat):
        return render(node.item, nested=True) + node.text
    if isinstance(node, Seq):
        text = " ".join(render(i, nested=True) for i in node.items)
        return f"({text})" if nested and len(node.items) > 1 else text
    if isinstance(node, Alt):
        if len(node.options) == 1:
            return render(node.options[0], nested)
        text = " | ".join(render(o) for o in node.options)
        return f"({text})" if nested else text
    raise TypeError(node)


def _walk(node, kind):
    """Every node of type `kind` inside `node` (not following rule references)."""
    if isinstance(node, kind):
        yield node
    if isinstance(node, Alt):
        for opt in node.options:
            yield from _walk(opt, kind)
    elif isinstance(node, Seq):
        for item in node.items:
            yield from _walk(item, kind)
    elif isinstance(node, Repeat):
        yield from _walk(node.item, kind)


class _WhitespaceFacts:
    """Per rule: can it match the empty string, and a non-empty whitespace-only string?

    Least fixpoint over the rules, so recursive rules are handled.
    """

    def __init__(self, rules: dict[str, Rule]):
        self.rules = rules
        self.empty = {name: False for name in rules}
        self.blank = {name: False for name in rules}
        changed = True
        while changed:
            changed = False
            for name, rule in rules.items():
                e, b = self._facts(rule.body)
                if (e, b) != (self.empty[name], self.blank[name]):
                    self.empty[name], self.blank[name] = e, b
                    changed = True

    def matches_blank(self, node) -> bool:
        return self._facts(node)[1]

    def _facts(self, node) -> tuple[bool, bool]:
        """(matches empty string, matches some non-empty whitespace-only string)."""
        if isinstance(node, Lit):
            return node.text == "", node.text != "" and all(c in WHITESPACE for c in node.text)
        if isinstance(node, CharClass):
            return False, any(node.matches(c) for c in WHITESPACE)
        if isinstance(node, AnyChar):
            return False, True
        if isinstance(node, TokenRef):
            return False, False
        if isinstance(node, Ref):
            return self.empty.get(node.name, False), self.blank.get(node.name, False)
        if isinstance(node, Repeat):
            e, b = self._facts(node.item)
            return node.lo == 0 or e, b and node.hi != 0
        if isinstance(node, Alt):
            facts = [self._facts(o) for o in node.options]
            return any(f[0] for f in facts), any(f[1] for f in facts)
        if isinstance(node, Seq):
            facts = [self._facts(i) for i in node.items]
            empty = all(f[0] for f in facts)
            blank = all(f[0] or f[1] for f in facts) and any(f[1] for f in facts)
            return empty, blank
        raise TypeError(node)


def _whitespace_facts(rules: dict[str, Rule]) -> _WhitespaceFacts:
    return _WhitespaceFacts(rules)
