"""GBNF helpers and validation, pure Python (no llama_cpp)."""
import sys

import pytest

from llmnav_local.errors import LlmnavError
from llmnav_local.llm.gbnf import (
    GrammarBuilder,
    GrammarError,
    Lit,
    alternatives,
    literal,
    parse_gbnf,
    rule_name,
    validate_gbnf,
)

GOOD = {
    "answer": 'root ::= "<answer>" ("yes" | "no") "</answer>"',
    "comments and hashes in literals": (
        '# a comment with "quotes" and [brackets\n'
        'root ::= "#" tag "# not a comment" # trailing comment\n'
        'tag ::= "<" [a-z]{1,12} ">"   # bounded\n'
    ),
    "multi-line alternatives and groups": (
        "root ::= call |\n"
        "  call call\n"
        "call ::= (\n"
        '    "<go>" name "</go>"\n'
        '  | "<stop/>"\n'
        ")\n"
        'name ::= "dining table" | "fridge" | "tv stand"\n'
    ),
    "escapes and ranges": (
        'root ::= "\\x41\\u00e9\\U0001F600\\t\\"\\\\" [\\]\\[\\-a-zA-Z0-9_] [^\\x00-\\x1F]{0,5}\n'
    ),
    "bounded whitespace and numbers": (
        'root ::= "{" ws num ws "}"\n'
        "num ::= \"-\"? [0-9]{1,6} (\".\" [0-9]{1,4})?\n"
        "ws ::= [ \\t\\n]{0,4}\n"
    ),
    "unbounded runs of non-whitespace": 'root ::= [a-z]+ ("," [a-z]+)*\n',
    "repetition forms": 'root ::= "a"{3} "b"{1,} "c"{0,2000} "d"?\n',
    "recursion": 'root ::= "(" inner ")"\ninner ::= "x" | "(" inner ")"\n',
    "token references": "root ::= <[42]> \"x\" !<[7]>\n",
    "non-ascii literal": 'root ::= "café" | "日本"\n',
    "empty alternative": 'root ::= "a" opt\nopt ::= "b" | \n',
    "negated class leaving one character": 'root ::= [^\\x01-\\x40\\x42-\\U0010FFFF]\n',
    "class including NUL and more": 'root ::= [\\x00-\\x7F]\n',
    "CRLF line ends": 'root ::= a\r\na ::= "x"\r\n',
}


@pytest.mark.parametrize("name", sorted(GOOD))
def test_known_good_grammars_pass(name):
    validate_gbnf(GOOD[name])


# (grammar, offending rule, words the message must contain)
BAD = {
    "underscore in a rule name": (
        'root ::= "<go>" tv-stand "</go>"\ntv_stand ::= "tv stand"\n', "tv_stand", ["tv_stand", "[a-zA-Z0-9-]"]
    ),
    "underscore in a reference": (
        'root ::= "<go>" tv_stand "</go>"\n', "root", ["'tv_stand'", "[a-zA-Z0-9-]"]
    ),
    "undefined rule": ('root ::= "<go>" name "</go>"\n', "root", ["undefined rule 'name'"]),
    "duplicate rule": ('root ::= name\nname ::= "a"\nname ::= "b"\n', "name", ["defined twice", "lines 2 and 3"]),
    "bound over 2000": ('root ::= item\nitem ::= [a-z]{0,2001}\n', "item", ["{0,2001}", "2000", "unbounded"]),
    "min over max": ('root ::= item\nitem ::= [a-z]{5,2}\n', "item", ["{5,2}", "minimum 5", "maximum 2"]),
    "min over 2000": ('root ::= item\nitem ::= "a"{2001}\n', "item", ["2001", "limit of 2000"]),
    "whitespace star": ('root ::= "a" ws "b"\nws ::= [ \\t\\n]*\n', "ws", ["unbounded [ \\t\\n]*", "{0,64}"]),
    "negated class plus": ('root ::= "\\"" text "\\""\ntext ::= [^"]+\n', "text", ['[^"]+', "whitespace"]),
    "rule that is whitespace, starred": ('root ::= "a" sp* "b"\nsp ::= " " | "\\n"\n', "root", ["sp*"]),
    "any char star": ('root ::= "<t>" .* "</t>"\n', "root", [".*"]),
    "open-ended bound over spaces": ('root ::= "a" " "{1,}\n', "root", ['" "{1,}', '" "{1,64}']),
    "group that can be all whitespace": ('root ::= ("x" | [ \\t])+\n', "root", ['("x" | [ \\t])+']),
    "unterminated string": ('root ::= "a" name\nname ::= "fridge\n', "name", ["unterminated string"]),
    "unterminated class": ('root ::= [a-z\n', "root", ["unterminated character class"]),
    "unknown escape": ('root ::= "a\\q"\n', "root", ["unknown escape"]),
    "unclosed group": ('root ::= ("a" | "b"\nx ::= "c"\n', "root", ["unclosed"]),
    "unbalanced paren": ('root ::= "a")\n', "root", ["unbalanced ')'"]),
    "dangling operator": ('root ::= * "a"\n', "root", ["nothing before it"]),
    "NUL in a literal": ('root ::= "a" nul\nnul ::= "\\x00"\n', "nul", ['"\\x00"', "never be produced"]),
    "class that matches nothing": ('root ::= [^\\x00-\\U0010FFFF]\n', "root", ["never be produced"]),
    "class of only NUL": ('root ::= [\\x00]\n', "root", ["never be produced"]),
    "garbage character": ('root ::= "a" ; "b"\n', "root", ["unexpected character ';'"]),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_grammar_names_the_rule(name):
    grammar, rule, words = BAD[name]
    with pytest.raises(GrammarError) as info:
        validate_gbnf(grammar)
    assert info.value.rule == rule
    assert f"rule '{rule}'" in str(info.value)
    for word in words:
        assert word in str(info.value)


def test_missing_root():
    with pytest.raises(GrammarError, match="no 'root' rule"):
        validate_gbnf('answer ::= "yes" | "no"\n')


def test_grammar_error_is_an_llmnav_error():
    assert issubclass(GrammarError, LlmnavError)


def test_line_numbers_are_reported():
    with pytest.raises(GrammarError) as info:
        validate_gbnf('root ::= a\n\n# comment\na ::= b\n')
    assert info.value.line == 4 and info.value.rule == "a"


def test_bounded_whitespace_in_a_recursive_rule_is_fine_but_starred_is_not():
    validate_gbnf('root ::= list\nlist ::= "x" (", " list){0,1}\n')
    with pytest.raises(GrammarError, match="rule 'root'"):
        validate_gbnf('root ::= item*\nitem ::= pad "x" | pad\npad ::= " "{0,2}\n')


@pytest.mark.parametrize(
    "text, expected",
    [
        ("yes", '"yes"'),
        ('say "hi"', '"say \\"hi\\""'),
        ("back\\slash", '"back\\\\slash"'),
        ("two\nlines\ttab\r", '"two\\nlines\\ttab\\r"'),
        ("bell\x07", '"bell\\x07"'),
        ("café 日本", '"café 日本"'),
        ("#", '"#"'),
        ("", '""'),
    ],
)
def test_literal_escapes(text, expected):
    assert literal(text) == expected


@pytest.mark.parametrize("text", ['a"b', "\\", "\\\\n", "#x", "[]-^", "\x00\x1f\x7f", "é\u2028😀", "]\"\\"])
def test_literal_round_trips_through_the_parser(text):
    (rule,) = parse_gbnf(f"root ::= {literal(text)}\n")
    (item,) = rule.body.options[0].items
    assert item == Lit(text)


@pytest.mark.parametrize(
    "text, expected",
    [("tv_stand", "tv-stand"), ("Dining Table", "Dining-Table"), ("café", "cafe"), ("a__b--c", "a-b-c"), ("x1", "x1")],
)
def test_rule_name(text, expected):
    assert rule_name(text) == expected


def test_rule_name_of_nothing_usable():
    with pytest.raises(GrammarError):
        rule_name("__")


def test_alternatives_dedupes_in_order():
    assert alternatives(["fridge", "sofa", "fridge", 'say "x"']) == '"fridge" | "sofa" | "say \\"x\\""'


def test_alternatives_needs_one():
    with pytest.raises(GrammarError):
        alternatives([])


def test_builder_puts_root_first_and_validates():
    b = GrammarBuilder()
    name = b.add(rule_name("object_name"), alternatives(["dining table", "fridge"]))
    b.add("root", literal("<goal>") + f" {name} " + literal("</goal>"))
    assert b.text() == (
        'root ::= "<goal>" object-name "</goal>"\n'
        'object-name ::= "dining table" | "fridge"\n'
    )


def test_builder_refuses_bad_names_duplicates_and_invalid_text():
    b = GrammarBuilder()
    with pytest.raises(GrammarError, match="tv_stand"):
        b.add("tv_stand", '"x"')
    b.add("root", "name")
    with pytest.raises(GrammarError, match="twice"):
        b.add("root", '"y"')
    with pytest.raises(GrammarError, match="undefined rule 'name'"):
        b.text()
    assert b.text(validate=False) == "root ::= name\n"


def test_gbnf_does_not_import_llama_cpp():
    import subprocess

    code = "import sys, llmnav_local.llm.gbnf; print('llama_cpp' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
