"""GBNF syntax in pure Python: a lexer and parser that mirror llama.cpp's
(`src/llama-grammar.cpp`: parse_space, parse_name, parse_char), into a small AST.

    >>> rule = parse_gbnf('root ::= "a" [0-9]{1,3}')[0]
    >>> rule.name, rule.line
    ('root', 1)
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from llmnav_local.errors import LlmnavError

MAX_REPETITION = 2000  # llama.cpp's MAX_REPETITION_THRESHOLD
WHITESPACE = frozenset(" \t\n\r\v\f")
_RULE_NAME_RE = re.compile(r"^[a-zA-Z0-9-]+$")


class GrammarError(LlmnavError):
    """A GBNF grammar that llama.cpp would reject, mis-read, or that invites runaway output."""

    def __init__(self, message: str, rule: str | None = None, line: int | None = None):
        super().__init__(message)
        self.rule = rule
        self.line = line


# ---------------------------------------------------------------------------------------------
# Tokenizer (mirrors llama.cpp's parse_space / parse_name / parse_char)


@dataclass(frozen=True)
class Token:
    kind: str  # NAME DEFINE STRING CLASS TOKEN DOT LPAREN RPAREN BAR STAR PLUS QMARK REPEAT NEWLINE EOF
    text: str
    line: int
    value: object = None  # STRING: str; CLASS: (negated, [(lo, hi)]); REPEAT: (min, max|None)


_SIMPLE = {"(": "LPAREN", ")": "RPAREN", "|": "BAR", "*": "STAR", "+": "PLUS", "?": "QMARK", ".": "DOT"}
_ESCAPES = {"t": "\t", "r": "\r", "n": "\n", "\\": "\\", '"': '"', "[": "[", "]": "]", "-": "-"}
_HEX_LEN = {"x": 2, "u": 4, "U": 8}
_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_")


class _Lexer:
    def __init__(self, text: str):
        self.src = text
        self.pos = 0
        self.line = 1
        self.rule: str | None = None  # rule being defined, for error messages

    def error(self, message: str) -> GrammarError:
        where = f"rule {self.rule!r}, line {self.line}" if self.rule else f"line {self.line}"
        return GrammarError(f"{where}: {message}", rule=self.rule, line=self.line)

    def tokens(self) -> list[Token]:
        out: list[Token] = []
        src = self.src
        while True:
            # spaces, tabs, comments; newlines are tokens (they end a rule at depth 0)
            while self.pos < len(src):
                ch = src[self.pos]
                if ch in " \t":
                    self.pos += 1
                elif ch == "#":
                    while self.pos < len(src) and src[self.pos] not in "\r\n":
                        self.pos += 1
                else:
                    break
            if self.pos >= len(src):
                out.append(Token("EOF", "", self.line))
                return out
            start = self.pos
            ch = src[self.pos]
            if ch in "\r\n":
                self.pos += 2 if src.startswith("\r\n", self.pos) else 1
                out.append(Token("NEWLINE", "\n", self.line))
                self.line += 1
            elif ch == '"':
                value = self._string()
                out.append(Token("STRING", src[start:self.pos], self.line, value))
            elif ch == "[":
                value = self._char_class()
                out.append(Token("CLASS", src[start:self.pos], self.line, value))
            elif ch == "<" or (ch == "!" and src.startswith("<", self.pos + 1)):
                end = src.find(">", self.pos)
                if end < 0 or "\n" in src[self.pos:end]:
                    raise self.error("unterminated token reference '<...>'")
                self.pos = end + 1
                out.append(Token("TOKEN", src[start:self.pos], self.line))
            elif ch == "{":
                value = self._repeat()
                out.append(Token("REPEAT", src[start:self.pos], self.line, value))
            elif src.startswith("::=", self.pos):
                self.pos += 3
                out.append(Token("DEFINE", "::=", self.line))
            elif ch in _SIMPLE:
                self.pos += 1
                out.append(Token(_SIMPLE[ch], ch, self.line))
            elif ch in _NAME_CHARS:
                while self.pos < len(src) and src[self.pos] in _NAME_CHARS:
                    self.pos += 1
                out.append(Token("NAME", src[start:self.pos], self.line))
            else:
                raise self.error(f"unexpected character {ch!r}")
            # the rule being defined, for messages: NAME followed by ::= at line start
            if out[-1].kind == "DEFINE" and len(out) >= 2 and out[-2].kind == "NAME":
                self.rule = out[-2].text

    def _char(self, terminator: str, what: str) -> str:
        """One (possibly escaped) character inside a string or class."""
        src = self.src
        if self.pos >= len(src) or src[self.pos] in "\r\n":
            raise self.error(f"unterminated {what} (no closing {terminator} on this line)")
        ch = src[self.pos]
        if ch != "\\":
            self.pos += 1
            return ch
        esc = src[self.pos + 1 : self.pos + 2]
        if esc in _ESCAPES:
            self.pos += 2
            return _ESCAPES[esc]
        if esc in _HEX_LEN:
            n = _HEX_LEN[esc]
            digits = src[self.pos + 2 : self.pos + 2 + n]
            if len(digits) != n or not all(c in "0123456789abcdefABCDEF" for c in digits):
                raise self.error(f"escape \\{esc} needs {n} hex digits in {what}")
            self.pos += 2 + n
            code = int(digits, 16)
            if code > 0x10FFFF:
                raise self.error(f"escape \\{esc}{digits} is not a Unicode code point")
            return chr(code)
        raise self.error(f"unknown escape '\\{esc}' in {what}")

    def _string(self) -> str:
        self.pos += 1  # opening quote
        chars = []
        while True:
            if self.pos < len(self.src) and self.src[self.pos] == '"':
                self.pos += 1
                return "".join(chars)
            chars.append(self._char('"', "string literal"))

    def _char_class(self) -> tuple[bool, list[tuple[str, str]]]:
        self.pos += 1  # opening bracket
        negated = self.src.startswith("^", self.pos)
        if negated:
            self.pos += 1
        ranges: list[tuple[str, str]] = []
        while True:
            if self.pos < len(self.src) and self.src[self.pos] == "]":
                self.pos += 1
                break
            lo = self._char("]", "character class")
            hi = lo
            # llama.cpp: '-' starts a range unless it is followed by ']'
            if self.src.startswith("-", self.pos) and self.src[self.pos + 1 : self.pos + 2] not in ("]", ""):
                self.pos += 1
                hi = self._char("]", "character class")
                if ord(hi) < ord(lo):
                    raise self.error(f"character range {lo!r}-{hi!r} is backwards")
            ranges.append((lo, hi))
        if not ranges:
            raise self.error("empty character class []")
        return negated, ranges

    def _repeat(self) -> tuple[int, int | None]:
        m = re.compile(r"\{[ \t]*(\d+)[ \t]*(?:(,)[ \t]*(\d*)[ \t]*)?\}").match(self.src, self.pos)
        if not m:
            raise self.error("malformed repetition, expected {m}, {m,} or {m,n}")
        self.pos = m.end()
        lo = int(m.group(1))
        if m.group(2) is None:
            return lo, lo
        return lo, int(m.group(3)) if m.group(3) else None


# ---------------------------------------------------------------------------------------------
# Parser into a small AST


@dataclass(frozen=True)
class Lit:
    text: str


@dataclass(frozen=True)
class CharClass:
    negated: bool
    ranges: tuple[tuple[str, str], ...]

    def matches(self, ch: str) -> bool:
        inside = any(lo <= ch <= hi for lo, hi in self.ranges)
        return inside != self.negated

    def producible(self) -> bool:
        """Whether some token can match: llama.cpp never lets a token starting with NUL through."""
        if not self.negated:
            return any(hi > "\x00" for _, hi in self.ranges)
        covered = 1  # code points below this are excluded by the class (NUL never counts)
        for lo, hi in sorted((ord(lo), ord(hi)) for lo, hi in self.ranges):
            if lo > covered:
                return True
            covered = max(covered, hi + 1)
        return covered <= 0x10FFFF


@dataclass(frozen=True)
class AnyChar:
    pass


@dataclass(frozen=True)
class TokenRef:
    text: str


@dataclass(frozen=True)
class Ref:
    name: str
    line: int


@dataclass(frozen=True)
class Seq:
    items: tuple


@dataclass(frozen=True)
class Alt:
    options: tuple  # of Seq


@dataclass(frozen=True)
class Repeat:
    item: object
    lo: int
    hi: int | None  # None: unbounded
    text: str  # the operator as written, for messages
    line: int


@dataclass(frozen=True)
class Rule:
    name: str
    body: Alt
    line: int


class _Parser:
    def __init__(self, tokens: list[Token]):
        self.toks = tokens
        self.i = 0
        self.rule = ""

    def peek(self) -> Token:
        return self.toks[self.i]

    def next(self) -> Token:
        tok = self.toks[self.i]
        self.i += 1
        return tok

    def skip_newlines(self) -> None:
        while self.peek().kind == "NEWLINE":
            self.i += 1

    def error(self, message: str, tok: Token) -> GrammarError:
        where = f"rule {self.rule!r}, line {tok.line}" if self.rule else f"line {tok.line}"
        return GrammarError(f"{where}: {message}", rule=self.rule or None, line=tok.line)

    def grammar(self) -> list[Rule]:
        rules = []
        self.skip_newlines()
        while self.peek().kind != "EOF":
            rules.append(self.rule_def())
            self.skip_newlines()
        return rules

    def rule_def(self) -> Rule:
        tok = self.next()
        if tok.kind != "NAME":
            self.rule = ""
            raise self.error(f"expected a rule name, found {tok.text!r}", tok)
        self.rule = tok.text
        _check_name(tok.text, tok.text, tok.line, defining=True)
        if self.peek().kind != "DEFINE":
            raise self.error(f"expected '::=' after rule name, found {self.peek().text!r}", self.peek())
        self.next()
        self.skip_newlines()  # llama.cpp allows a newline right after ::=
        body = self.alternates(nested=False)
        end = self.peek()
        if end.kind == "RPAREN":
            raise self.error("unbalanced ')'", end)
        if end.kind not in ("NEWLINE", "EOF"):
            raise self.error(f"expected end of line, found {end.text!r}", end)
        return Rule(tok.text, body, tok.line)

    def alternates(self, nested: bool) -> Alt:
        options = [self.sequence(nested)]
        while self.peek().kind == "BAR":
            self.next()
            self.skip_newlines()  # a newline after '|' continues the rule
            options.append(self.sequence(nested))
        return Alt(tuple(options))

    def sequence(self, nested: bool) -> Seq:
        items: list = []
        while True:
            if nested:
                self.skip_newlines()
            tok = self.peek()
            if tok.kind == "STRING":
                self.next()
                items.append(Lit(tok.value))
            elif tok.kind == "CLASS":
                self.next()
                negated, ranges = tok.value
                items.append(CharClass(negated, tuple(ranges)))
            elif tok.kind == "DOT":
                self.next()
                items.append(AnyChar())
            elif tok.kind == "TOKEN":
                self.next()
                items.append(TokenRef(tok.text))
            elif tok.kind == "NAME":
                self.next()
                if self.peek().kind == "DEFINE":  # only reachable inside '(' or on one line
                    hint = " (unclosed '('?)" if nested else ""
                    raise self.error(f"rule {tok.text!r} starts before this one ends{hint}", tok)
                _check_name(tok.text, self.rule, tok.line, defining=False)
                items.append(Ref(tok.text, tok.line))
            elif tok.kind == "LPAREN":
                self.next()
                inner = self.alternates(nested=True)
                self.skip_newlines()
                close = self.next()
                if close.kind != "RPAREN":
                    raise self.error(f"expected ')', found {close.text or 'end of input'!r}", close)
                items.append(inner)
            elif tok.kind in ("STAR", "PLUS", "QMARK", "REPEAT"):
                self.next()
                if not items:
                    raise self.error(f"'{tok.text}' has nothing before it to repeat", tok)
                if tok.kind == "REPEAT":
                    lo, hi = tok.value
                    if lo > MAX_REPETITION:
                        raise self.error(f"repetition {tok.text}: minimum {lo} exceeds llama.cpp's limit of {MAX_REPETITION}", tok)
                    if hi is not None and hi > MAX_REPETITION:
                        raise self.error(
                            f"repetition {tok.text}: maximum {hi} exceeds llama.cpp's limit of "
                            f"{MAX_REPETITION}, which would silently make it unbounded",
                            tok,
                        )
                    if hi is not None and lo > hi:
                        raise self.error(f"repetition {tok.text}: minimum {lo} is greater than maximum {hi}", tok)
                else:
                    lo, hi = {"STAR": (0, None), "PLUS": (1, None), "QMARK": (0, 1)}[tok.kind]
                items[-1] = Repeat(items[-1], lo, hi, tok.text, tok.line)
            elif tok.kind == "DEFINE":
                raise self.error("unexpected '::='", tok)
            else:  # BAR RPAREN NEWLINE EOF end the sequence
                if tok.kind == "EOF" and nested:
                    raise self.error("unclosed '('", tok)
                return Seq(tuple(items))


def _check_name(name: str, rule: str, line: int, defining: bool) -> None:
    if _RULE_NAME_RE.match(name):
        return
    bad = sorted({c for c in name if not (c.isascii() and (c.isalnum() or c == "-"))})
    what = f"rule name {name!r}" if defining else f"reference to {name!r}"
    raise GrammarError(
        f"rule {rule!r}, line {line}: {what} contains {''.join(bad)!r}; llama.cpp allows only "
        f"[a-zA-Z0-9-] (it would fail to load the grammar)",
        rule=rule,
        line=line,
    )


def parse_gbnf(text: str) -> list[Rule]:
    """Parse GBNF into rules; raises GrammarError on syntax errors (name-charset included)."""
    return _Parser(_Lexer(text).tokens()).grammar()
