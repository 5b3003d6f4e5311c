"""Choosing the goal: the model states it where plain language expects it, and a local model's
likelihood picks among the candidates the grammar allows (SayCan-style).

    "<thinking>Goal: the " + one of
        "fridge." | "sink." | ...                    every object word of the scene
        "point "                                     then x, y copied from the instruction, or a
                                                     relation: "between the " / "left of the " ...
                                                     and its object(s), each ranked in turn

After the robot arrives, the next turn decides between "All goals reached." and "Goal: the "
(another goal of a multi-goal instruction). A relation is a candidate only when the instruction
has its words ("between", "left", ...); with the guard on, so is a point (two numbers) and a second
goal ("then", "after", or an object not reached yet): a small model otherwise finds them likelier
than the one object the person named.
"""
from __future__ import annotations

import math
import time

from llmnav_local.agent.grammar import (FINISHED, GOAL_PREFIX, GOAL_SUFFIX, POINT_WORD, finish_grammar,
                                        goal_grammar, goal_words, point_grammar)
from llmnav_local.agent.goal_text import (_plain, cued_relations, echo, instruction_point, involved_objects,
                                          named_objects, names_several_goals, objects_in_said_order,
                                          says_sequence)
from llmnav_local.agent.grounding import Decision, by_kind, by_use
from llmnav_local.agent.kinds import KindGrounder
from llmnav_local.agent.language import ENGLISH, Language, load_language
from llmnav_local.agent.lexicon import Lexicon
from llmnav_local.agent.meaning_rule import MeaningRule
from llmnav_local.agent.navtools import arrived_at
from llmnav_local.agent.session import Session
from llmnav_local.llm.base import Completion
from llmnav_local.robotics.relations import RELATIONS, TWO_OBJECTS
from llmnav_local.robotics.scene import normalize_word



FIRST_GOAL = ENGLISH.lead("first_goal")  # ranked, for an instruction that names several goals
NEXT_GOAL = ENGLISH.lead("next_goal")  # ranked, after an arrival
# An instruction that names no object, point or relation (an implicit need, "I'm thirsty") is first
# matched to one of the scene's uses, then the use's object is the goal:
#   <thinking>The user said: "I'm thirsty." The need: drink. Goal: the fridge.</thinking>
NEED_LEAD = ENGLISH.leads["need"]  # the language file's `need` lead, with its {instruction} field
NEED_GOAL = ENGLISH.lead("need_goal")
def interpret_grammar(letters: str) -> str:
    """The interpretation: a few words of the language's letters and a full stop, bounded (the
    model's own words, not the scene's)."""
    return f'root ::= [{letters} ] [{letters} \'-]{{1,47}} "."'


INTERPRET_GRAMMAR = interpret_grammar("a-z")  # English (instructions/language/en.toml: letters)
INTERPRET_MAX_TOKENS = 16
NULL_CACHE_SIZE = 64
_NULL_CACHE: dict[tuple, list[float]] = {}  # (model, prompt, options) -> null scores


class GoalChooser:
    """Decides the stated goal of a "goal" turn with the model (ranked when it can score)."""

    def __init__(self, model, session: Session, guard: bool, rank: bool = True, calibrate: bool = True,
                 rule: MeaningRule | None = None, lang: Language | None = None, lexicon: Lexicon | None | str = "auto"):
        self.model, self.session, self.guard = model, session, guard
        self.rank = rank and getattr(model, "supports_scoring", False)
        # the meaning step's calibration against a content-free instruction (PMI); off: likelihood alone
        self.rule = rule or (MeaningRule() if calibrate else MeaningRule(prior=0.0))
        self.lang = lang or load_language()
        # grounding by kind; its lexicon ("auto": the installed one; None: off) opens when first
        # needed, so an instruction that names its object never waits for it
        self.kinds = KindGrounder(session.scene, self.lang, lexicon)
        self.considered: list[list[str]] = []  # the candidate words of each goal decision, in order

    def first(self, prompt: str, instruction: str, reached: list[str], kw: dict) -> Decision:
        """Complete "<thinking>Goal: the " (the prompt ends before it). Ranked with the guard, an
        instruction that names several goals reads "First goal: the ", a later goal "Next goal:
        the ": the order is said where the model chooses."""
        emit = kw["on_text"]
        prefix = GOAL_PREFIX
        if self.rank and self.guard:
            prefix = NEXT_GOAL if reached else FIRST_GOAL if self._says_several(instruction) else prefix
        t0 = time.perf_counter()
        if self.rank and self.guard and not reached and self._names_nothing(instruction):
            words = self._candidates(reached, instruction)
            meaning = (self._by_use(instruction, words, t0) or self._by_kind(instruction, words, t0)
                       or self._by_meaning(prompt, instruction, words, t0))
            if meaning is not None:
                emit(meaning.prefix + (meaning.stated + GOAL_SUFFIX if meaning.stated else "</thinking>\n"))
                return meaning
        emit(prefix)
        head = prompt + prefix
        if not self.rank:
            out = self.model.complete(head, goal_grammar(self.session), **dict(kw, on_text=None))
            stated = out.text[: -len(GOAL_SUFFIX)] if out.text.endswith(GOAL_SUFFIX) else out.text.strip()
            emit(stated + GOAL_SUFFIX)
            return Decision(stated, out)
        words = self._candidates(reached, instruction)
        self.considered.append(list(words))
        copied = instruction_point(instruction) if self.guard else None
        if copied is not None and POINT_WORD + copied in reached:
            copied = None
        relations = cued_relations(instruction)
        point = copied is not None or bool(relations) or not self.guard
        named = named_objects(instruction, self.session)
        # the point without ranking it against the objects, where the instruction's structure says it:
        # a relation of two objects said in full with both named ("between the sink and the stove":
        # only which objects is ranked), or two numbers and no object named (the objects would be
        # candidates only because nothing is named, and the model can prefer one)
        point_only = self.guard and (
            (copied is None and len(named) >= 2 and any(r in TWO_OBJECTS for r in relations))
            or (copied is not None and not relations and not named))
        only = None if point else self._only_object(words, instruction)
        if only is None and not point:
            only = self._next_in_said_order(words, instruction, reached)
        if only is not None:  # every candidate is one object: nothing for the model to decide
            emit(only + GOAL_SUFFIX)
            return Decision(only, Completion(text=only, seconds=time.perf_counter() - t0), prefix)
        if point_only:
            best = len(words)
        else:
            best, _ = self.model.best_option(head, [w + GOAL_SUFFIX[0] for w in words] + [POINT_WORD] * point)
        extra = Completion.empty()
        if best < len(words):
            stated = words[best]
        else:
            stated, extra = self._point(head + POINT_WORD, copied, relations, words, kw)
        emit(stated + GOAL_SUFFIX)
        return Decision(stated, Completion(text=stated, seconds=time.perf_counter() - t0 - extra.seconds).then(extra),
                        prefix)

    def _only_object(self, words: list[str], instruction: str) -> str | None:
        """When every candidate word names the same object ("fridge", "refrigerator"), the word
        for it: the longest the instruction itself uses, else the first. None: several objects."""
        find = self.session.scene.find
        if not words or len({find(w).name for w in words}) > 1:
            return None
        text = _plain(instruction)
        used = [w for w in words if f" {normalize_word(w)} " in text]
        return max(used, key=len) if used else words[0]

    def _next_in_said_order(self, words: list[str], instruction: str, reached: list[str]) -> str | None:
        """With the guard, an instruction that names several objects and says they follow in that
        order (the language file's in-order cues, and none that may turn it round): the first named
        object no goal reached involves, by the word the instruction uses. None: the model ranks."""
        if not self.guard or self.lang.has_negation(instruction) or not self.lang.keeps_order(instruction):
            return None
        order = objects_in_said_order(instruction, self.session.scene)
        if not order or len(order) < 2:
            return None
        done = involved_objects(reached, self.session)
        find = self.session.scene.find
        for name in order:
            if name in done:
                continue
            mine = [w for w in words if find(w).name == name]
            return self._only_object(mine, instruction) if mine else None
        return None

    def _by_use(self, instruction: str, words: list[str], t0: float) -> Decision | None:
        """Grounding by use (agent.grounding.by_use); None: not decided here."""
        return by_use(instruction, self.session.scene, self.lang, self._object_words(words), t0)

    def _by_kind(self, instruction: str, words: list[str], t0: float) -> Decision | None:
        """Grounding by kind (agent.grounding.by_kind); None: not decided here."""
        return by_kind(instruction, self.kinds, self.lang, self._object_words(words), t0)

    def _object_words(self, words: list[str]) -> dict[str, str]:
        """The candidates' objects, in order: object name -> its first candidate word."""
        find, names = self.session.scene.find, {}
        for w in words:
            names.setdefault(find(w).name, w)
        return names

    def _by_meaning(self, prompt: str, instruction: str, words: list[str], t0: float) -> Decision | None:
        """An instruction that names nothing of the room (a need, a synonym, a misspelling, or an
        object that is not here): the model says what it means among the room's objects, or
        "none of them". Scored per object name (one option per object, so an object with many
        aliases does not split its mass), calibrated by the content-free instruction (PMI, so a
        short or generic name is not likelier after every instruction), see MeaningRule."""
        lang, rule = self.lang, self.rule
        names = self._object_words(words)  # object name -> its first candidate word
        if not names:
            return None
        objects = list(names)
        if rule.aside_weight and hasattr(self.model, "aside_soon"):
            self.model.aside_soon()  # its context loads while the terms before it are scored
        options = self.meaning_options(objects)
        lead = lang.lead("meaning", instruction=echo(instruction))
        terms: list[tuple[list[float], float]] = []  # (scores over options + none, weight)
        if rule.means_weight:
            terms.append((self._meaning_pmi(prompt, lead, instruction, options), rule.means_weight))
        if rule.listed_weight:
            terms.append((self._listed(prompt, instruction, objects, options), rule.listed_weight))
        if rule.channel_weight:
            terms.append((self._channel(prompt, instruction, objects) + [0.0], rule.channel_weight))
        interpretation = None
        if rule.interpret_weight:
            interpretation = self.interpret(prompt, instruction)
            lead = lang.lead("meaning_interpreted", instruction=echo(instruction), interpretation=interpretation)
            terms.append((self._meaning_pmi(prompt, lead, instruction, options), rule.interpret_weight))
        if rule.aside_weight:
            terms.append((self._aside(instruction, objects, options), rule.aside_weight))
        if not terms:
            raise ValueError("MeaningRule: every term has weight 0")
        # the first term as it is (a single term keeps its own scale), each other as a share of its total
        first, first_weight = terms[0]
        scores = list(first) if first_weight == 1.0 else [first_weight * v for v in first]
        for term, weight in terms[1:]:
            scores = _combine(scores, term, weight)
        obj_scores = scores[:-1]
        none_score = scores[-1] + rule.none_bias
        # "none of them" against the best object on the meaning's own (calibrated) scale
        if none_score > max(obj_scores):
            ranked = sorted([*zip(objects, obj_scores), ("none", none_score)], key=lambda kv: -kv[1])
            return Decision(None, Completion(text="", seconds=time.perf_counter() - t0), lead + options[-1],
                            absent=True, candidates=[(c, round(v, 3)) for c, v in ranked],
                            interpretation=interpretation)
        if rule.need_weight:  # then the objects, with the share of the need lead their own uses take
            obj_scores = _combine(obj_scores, self._need_shares(prompt, instruction, objects), rule.need_weight)
        order = sorted(range(len(objects)), key=lambda i: -obj_scores[i])
        # best first; "none of them" last, with its own score on the meaning's scale
        ranked = [(objects[i], round(obj_scores[i], 3)) for i in order] + [("none", round(none_score, 3))]
        spent = Completion(text="", seconds=time.perf_counter() - t0)
        best = order[0]
        unsure = None
        if len(order) > 1 and obj_scores[best] - obj_scores[order[1]] < rule.unsure_margin:
            unsure = (objects[best], objects[order[1]])
        stated = names[objects[best]]
        return Decision(stated, Completion(text=stated, seconds=spent.seconds), lead + options[best] + lang.lead("need_goal"),
                        later=GOAL_PREFIX, candidates=ranked, unsure=unsure, interpretation=interpretation)

    def meaning_options(self, objects: list[str]) -> list[str]:
        """The meaning step's options: one per object, then "none of them" (the language's leads)."""
        return [self.lang.lead("meaning_option", object=n) for n in objects] + [self.lang.lead("meaning_none")]

    def restate(self, decision: Decision, name: str) -> Decision:
        """The meaning decision with `name` (one of its close two) as the goal: a person's answer."""
        find, option = self.session.scene.find, (lambda n: self.lang.lead("meaning_option", object=n))
        if not decision.unsure or name not in decision.unsure or decision.stated is None:
            return decision
        tail = option(find(decision.stated).name) + self.lang.lead("need_goal")
        lead = decision.prefix[: -len(tail)] if decision.prefix.endswith(tail) else decision.prefix
        return Decision(name, decision.completion, lead + option(name) + self.lang.lead("need_goal"),
                        later=decision.later,
                        candidates=decision.candidates, unsure=decision.unsure,
                        interpretation=decision.interpretation)

    def _need_shares(self, prompt: str, instruction: str, objects: list[str]) -> list[float]:
        """Per object, the log of the share of the need lead's probability that its uses take."""
        find = self.session.scene.find
        uses = [(i, u) for i, n in enumerate(objects) for u in find(n).uses]
        if not uses:
            return [0.0] * len(objects)
        lead = self.lang.lead("need", instruction=echo(instruction))
        got = self.model.score_options(prompt + lead, [u + "." for _, u in uses])
        per: list[list[float]] = [[] for _ in objects]
        for (i, _), v in zip(uses, got):
            per[i].append(v)
        total = _logsumexp(got)
        return [(_logsumexp(v) - total) if v else -30.0 for v in per]

    def interpret(self, prompt: str, instruction: str) -> str:
        """What the instruction asks for in the model's own words, generated greedily under a small
        grammar (a few lowercase words): a synonym or a need said plainly ("a sofa", "somewhere to
        wash my hands"), which the ranked choice then sees. Deterministic (temperature 0)."""
        head = prompt + self.lang.lead("interpret", instruction=echo(instruction))
        out = self.model.complete(head, interpret_grammar(self.lang.letters), max_tokens=INTERPRET_MAX_TOKENS,
                                  temperature=0.0)
        text = out.text.strip()
        return (text[:-1] if text.endswith(".") else text).strip() or "something"

    def _interpreted(self, prompt: str, instruction: str, interpretation: str, options: list[str]) -> list[float]:
        """The meaning options with the interpretation in the lead, as PMI (see _meaning_pmi)."""
        lead = self.lang.lead("meaning_interpreted", instruction=echo(instruction), interpretation=interpretation)
        return self._meaning_pmi(prompt, lead, instruction, options)

    def _meaning_pmi(self, prompt: str, lead: str, instruction: str, options: list[str]) -> list[float]:
        """The meaning options after `lead`, minus prior * their score after the plain meaning lead
        with the content-free instruction (likelihood alone when the prompt has no clean
        counterfactual, or MeaningRule.prior is 0)."""
        raw = self.model.score_options(prompt + lead, options)
        null = self._null_scores(prompt, instruction, options, "meaning") if self.rule.prior else None
        return [r - self.rule.prior * n for r, n in zip(raw, null)] if null is not None else list(raw)

    def _aside(self, instruction: str, objects: list[str], options: list[str], examples: tuple | None = None) -> list[float]:
        """The meaning options after a plain question of their own (the language's aside_question
        and aside_answer, in the model's chat template, no agent prompt), as PMI against the same
        question about the content-free instruction (MeaningRule.prior). The language's worked
        examples (`aside_examples`, rooms of their own) come first as earlier questions and their
        answers; they are the same for every room, so their KV state is reused. Scored in the
        model's second context (`aside()`, where it has one), so the conversation's KV state stays."""
        model = self.model.aside() if hasattr(self.model, "aside") else self.model
        lang = self.lang
        examples = lang.aside_examples if examples is None else examples
        shown: list[dict] = []
        for names, said, means in examples:
            shown.append({"role": "user", "content": lang.lead("aside_question", objects=", ".join(names),
                                                               instruction=said)})
            answer = lang.lead("meaning_option", object=means) if means else lang.lead("meaning_none")
            shown.append({"role": "assistant", "content": lang.lead("aside_answer") + answer})

        def asked(said: str) -> str:
            question = lang.lead("aside_question", objects=", ".join(objects), instruction=said)
            return model.format_chat(shown + [{"role": "user", "content": question}]) + lang.lead("aside_answer")

        raw = model.score_options(asked(echo(instruction)), options)
        if not self.rule.prior:
            return list(raw)
        cached = getattr(model, "score_options_cached", model.score_options)
        null = cached(asked(self.lang.lead("null_instruction")), options)
        return [r - self.rule.prior * n for r, n in zip(raw, null)]

    def _listed(self, prompt: str, instruction: str, objects: list[str], options: list[str]) -> list[float]:
        """The meaning options after the lead that lists the room's objects, as PMI (MeaningRule.prior)."""
        listing = ", ".join(objects)
        raw = self.model.score_options(
            prompt + self.lang.lead("meaning_listed", instruction=echo(instruction), objects=listing), options)
        nprompt = self._null_prompt(prompt, instruction)
        if nprompt is None or not self.rule.prior:
            return list(raw)
        null = self._cached(nprompt + self.lang.lead("meaning_listed", instruction=self.lang.lead("null_instruction"),
                                                     objects=listing), options)
        return [r - self.rule.prior * n for r, n in zip(raw, null)]

    def _channel(self, prompt: str, instruction: str, objects: list[str]) -> list[float]:
        """Per object, log P(instruction | said by it) - log P(instruction | said in the room), both
        after the content-free instruction (so the instruction itself is not in view): the noisy
        channel (Min et al. 2022), which a short or generic object name cannot win by its prior."""
        nprompt = self._null_prompt(prompt, instruction)
        if nprompt is None:
            return [0.0] * len(objects)
        said = " " + echo(instruction)
        head = nprompt + self.lang.lead("channel_by")
        parts = [self.lang.lead("channel_option", object=n) for n in objects]
        part = self._cached(head, parts)
        full = self.model.score_options(head, [p + said for p in parts])
        room = self.model.score_options(nprompt + self.lang.lead("channel_room"), [said])[0]
        return [f - p - room for f, p in zip(full, part)]

    def _null_prompt(self, prompt: str, instruction: str) -> str | None:
        """The same prompt with the content-free instruction in the instruction's place (None: the
        chat template rewrote the instruction, so there is no clean counterfactual prompt)."""
        at = prompt.rfind(instruction)
        if at < 0 or not instruction:
            return None
        return prompt[:at] + self.lang.lead("null_instruction") + prompt[at + len(instruction):]

    def _cached(self, head: str, options: list[str]) -> list[float]:
        """score_options of a head that does not depend on the instruction: the model's own cache
        when it has one (llama.cpp: in the process and on disk), else kept in this process."""
        cached = getattr(self.model, "score_options_cached", None)
        if cached is not None:
            return cached(head, options)
        key = (getattr(self.model, "name", ""), id(self.model), head, tuple(options))
        if key not in _NULL_CACHE:
            if len(_NULL_CACHE) >= NULL_CACHE_SIZE:
                _NULL_CACHE.pop(next(iter(_NULL_CACHE)))
            _NULL_CACHE[key] = self.model.score_options(head, options)
        return _NULL_CACHE[key]

    def _null_scores(self, prompt: str, instruction: str, options: list[str], lead: str = "need") -> list[float] | None:
        """The options' log-likelihoods after a content-free instruction in the same place (the
        same prompt with the language's null instruction): what the model expects whatever was
        said. Short, generic options ("food.", "the tv.") are likely after any instruction;
        calibrating by this prior (Holtzman et al. 2021, "Surface Form Competition") ranks what
        this instruction adds. Cached per process: it depends on the scene and the model only."""
        null_prompt = self._null_prompt(prompt, instruction)
        if null_prompt is None:
            return None
        null = self.lang.lead("null_instruction")
        head = null_prompt + (self.lang.lead("need", instruction=null) if lead == "need"
                              else self.lang.lead("meaning", instruction=null))
        return self._cached(head, options)

    def _candidates(self, reached: list[str], instruction: str = "") -> list[str]:
        """Object words not reached yet for this instruction. With the guard, also:
        - not the object the robot already stands at (a person does not ask to be taken where
          they are, and a small model otherwise re-states the previous instruction's goal and
          completes without a drive);
        - only the objects the instruction names, when it names any not reached yet (grounding
          by name: "the couch" is the sofa; a model ranks among the named ones, e.g. the order
          of "the fridge, then the sink"). An instruction that names none (an implicit need,
          "I'm thirsty") leaves every object to the model.
        Never empty while the scene has an object left."""
        find = self.session.scene.find
        words = [w for w in goal_words(self.session) if find(w).name not in reached]
        if self.guard:
            words = [w for w in words if not arrived_at(self.session, w)] or words
            named = named_objects(instruction, self.session)
            if not self.lang.has_negation(instruction):  # "not the sofa" names what is not wanted
                words = [w for w in words if find(w).name in named] or words
        return words

    def _names_nothing(self, instruction: str) -> bool:
        """No point (two numbers), no relation cue, and no object named, or only named in a
        negation ("somewhere to sit that isn't the sofa"): what is meant is for the meaning step,
        which reads the whole instruction."""
        if instruction_point(instruction) is not None or cued_relations(instruction, self.lang):
            return False
        return not named_objects(instruction, self.session) or self.lang.has_negation(instruction)

    def _says_several(self, instruction: str) -> bool:
        """Several goals, for the lead: a sequence word, or several objects named outside a
        two-object relation ("between the A and the B" is one goal)."""
        if says_sequence(instruction):
            return True
        return names_several_goals(instruction, self.session) and not set(cued_relations(instruction)) & set(TWO_OBJECTS)

    def _named_goal_left(self, instruction: str, reached: list[str]) -> bool:
        """A sequence word ("then", "after that") and an object the instruction names that no goal
        reached so far involves: the instruction itself says another goal follows."""
        if not says_sequence(instruction):
            return False
        return bool(named_objects(instruction, self.session) - involved_objects(reached, self.session))

    def next_or_finish(self, prompt: str, instruction: str, reached: list[str], kw: dict) -> Decision:
        """After an arrival: "All goals reached." or another goal (only if the instruction names several)."""
        if self.guard and not names_several_goals(instruction, self.session, reached):
            return Decision(None, Completion.empty())
        if self.guard and self._named_goal_left(instruction, reached):  # "..., then the sink": nothing to ask
            return self.first(prompt, instruction, reached, kw)
        head = prompt + "<thinking>"
        t0 = time.perf_counter()
        if self.rank:
            another = (NEXT_GOAL if self.guard else GOAL_PREFIX)[len("<thinking>"):]
            best, _ = self.model.best_option(head, [FINISHED, another])
            done, spent = best == 0, Completion(text="", seconds=time.perf_counter() - t0)
        else:
            spent = self.model.complete(head, finish_grammar(), **dict(kw, on_text=None))
            done = spent.text.startswith(FINISHED)
        if done:
            return Decision(None, spent)
        decision = self.first(prompt, instruction, reached, kw)
        return Decision(decision.stated, spent.then(decision.completion), decision.prefix)

    def _point(self, head: str, copied: str | None, relations: list[str], words: list[str],
               kw: dict) -> tuple[str, Completion]:
        """After "Goal: the point ": the instruction's numbers (copied, as written), a relation to
        objects ("between the "), or, unguarded, coordinates the model writes under the grammar."""
        leads = [f"{rel} the " for rel in relations]
        options = ([copied + GOAL_SUFFIX[0]] if copied is not None else []) + leads
        if options:
            best, _ = self.model.best_option(head, options) if len(options) > 1 else (0, None)
            if copied is not None and best == 0:
                return POINT_WORD + copied, Completion.empty()
            return POINT_WORD + self._place(head, options[best], words), Completion.empty()
        out = self.model.complete(head, point_grammar(), **dict(kw, on_text=None))
        text = out.text[: -len(GOAL_SUFFIX)] if out.text.endswith(GOAL_SUFFIX) else out.text.strip()
        return POINT_WORD + text, out

    def _place(self, head: str, lead: str, words: list[str]) -> str:
        """Rank the relation's object(s): "between the " -> "sink" -> " and the " -> "stove"."""
        two = lead[:-len(" the ")] in TWO_OBJECTS
        first, _ = self.model.best_option(head + lead, [w + (" and the " if two else GOAL_SUFFIX[0]) for w in words])
        stated = lead + words[first]
        if not two:
            return stated
        taken = self.session.scene.find(words[first]).name
        others = [w for w in words if self.session.scene.find(w).name != taken]
        second, _ = self.model.best_option(head + stated + " and the ", [w + GOAL_SUFFIX[0] for w in others])
        return f"{stated} and the {others[second]}"



def _logsumexp(xs) -> float:
    top = max(xs)
    return top + math.log(sum(math.exp(x - top) for x in xs))


def _combine(a: list[float], b: list[float], weight: float) -> list[float]:
    """Two per-object log scores as shares of their own totals, added (b weighted)."""
    za, zb = _logsumexp(a), _logsumexp(b)
    return [(x - za) + weight * (y - zb) for x, y in zip(a, b)]
