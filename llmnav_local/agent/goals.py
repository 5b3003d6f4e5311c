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

import re
import time
from dataclasses import dataclass

from llmnav_local.agent.grammar import (FINISHED, GOAL_PREFIX, GOAL_SUFFIX, POINT_WORD, finish_grammar,
                                        goal_grammar, goal_words, point_grammar)
from llmnav_local.agent.navtools import arrived_at
from llmnav_local.agent.session import Session
from llmnav_local.llm.base import Completion
from llmnav_local.robotics.relations import RELATIONS, TWO_OBJECTS
from llmnav_local.robotics.scene import normalize_word

NUMBER = re.compile(r"[-+−]?\d+(?:\.\d+)?")
GRAMMAR_NUMBER = re.compile(r"-?[0-9]{1,3}(?:\.[0-9]{1,3})?")  # grammars/common.gbnf: number
SEQUENCE_WORDS = re.compile(r"\b(then|after|afterwards|finally|before|also)\b")
RELATION_WORDS = {"between": r"\bbetween\b|\bmidway\b|\bhalfway\b", "left of": r"\bleft\b", "right of": r"\bright\b",
                  "in front of": r"\bfront\b", "behind": r"\bbehind\b", "next to": r"\bnext to\b|\bbeside\b"}


FIRST_GOAL = "<thinking>First goal: the "  # ranked, for an instruction that names several goals
NEXT_GOAL = "<thinking>Next goal: the "  # ranked, after an arrival


@dataclass
class Decision:
    stated: str | None  # "fridge", "point 1.2, -0.5", "point left of the bed"; None: all goals reached
    completion: Completion
    prefix: str = GOAL_PREFIX  # the thinking text before the stated goal


def instruction_point(instruction: str) -> str | None:
    """The first two numbers of an instruction, as written ("x=-0.4 y=2.73" -> "-0.4, 2.73");
    None when it has fewer than two, or one does not fit the grammar's number rule."""
    nums = [n.replace("\u2212", "-").lstrip("+") for n in NUMBER.findall(instruction)[:2]]
    if len(nums) < 2 or not all(GRAMMAR_NUMBER.fullmatch(n) for n in nums):
        return None
    return f"{nums[0]}, {nums[1]}"


def cued_relations(instruction: str) -> list[str]:
    """Relations whose words the instruction uses: "stop between the bed and the desk" -> ["between"]."""
    text = instruction.lower()
    return [rel for rel in RELATIONS if re.search(RELATION_WORDS[rel], text)]


def _plain(text: str) -> str:
    return " " + normalize_word(re.sub(r"[^\w\s-]", " ", text)) + " "


def named_objects(instruction: str, session: Session) -> set[str]:
    """The scene's objects the instruction names, by name or alias ("the couch" -> sofa)."""
    text = _plain(instruction)
    return {o.name for o in session.scene.objects for w in o.words if f" {normalize_word(w)} " in text}


def names_several_goals(instruction: str, session: Session, reached: list[str] = ()) -> bool:
    """True when the instruction may hold another goal: a sequence word ("then", "after"), or two
    objects named of which one is in no goal reached so far ("between the sink and the stove" is
    one goal). Never more goals than the instruction names objects, and at least two."""
    text = _plain(instruction)
    named = named_objects(instruction, session)
    if len(reached) >= max(2, len(named)):
        return False
    return bool(SEQUENCE_WORDS.search(text)) or (len(named) >= 2 and bool(named - involved_objects(reached, session)))


def involved_objects(reached: list[str], session: Session) -> set[str]:
    """The objects the goals reached so far name ("point between the sink and the stove": both)."""
    return {o.name for goal in reached for o in session.scene.objects
            if any(f" {normalize_word(w)} " in f" {normalize_word(goal)} " for w in o.words)}


class GoalChooser:
    """Decides the stated goal of a "goal" turn with the model (ranked when it can score)."""

    def __init__(self, model, session: Session, guard: bool, rank: bool = True):
        self.model, self.session, self.guard = model, session, guard
        self.rank = rank and getattr(model, "supports_scoring", False)

    def first(self, prompt: str, instruction: str, reached: list[str], kw: dict) -> Decision:
        """Complete "<thinking>Goal: the " (the prompt ends before it). Ranked with the guard, an
        instruction that names several goals reads "First goal: the ", a later goal "Next goal:
        the ": the order is said where the model chooses."""
        emit = kw["on_text"]
        prefix = GOAL_PREFIX
        if self.rank and self.guard:
            prefix = NEXT_GOAL if reached else FIRST_GOAL if self._says_several(instruction) else prefix
        emit(prefix)
        head = prompt + prefix
        t0 = time.perf_counter()
        if not self.rank:
            out = self.model.complete(head, goal_grammar(self.session), **dict(kw, on_text=None))
            stated = out.text[: -len(GOAL_SUFFIX)] if out.text.endswith(GOAL_SUFFIX) else out.text.strip()
            emit(stated + GOAL_SUFFIX)
            return Decision(stated, out)
        words = self._candidates(reached, instruction)
        copied = instruction_point(instruction) if self.guard else None
        if copied is not None and POINT_WORD + copied in reached:
            copied = None
        relations = cued_relations(instruction)
        point = copied is not None or bool(relations) or not self.guard
        best, _ = self.model.best_option(head, [w + GOAL_SUFFIX[0] for w in words] + [POINT_WORD] * point)
        extra = Completion.empty()
        if best < len(words):
            stated = words[best]
        else:
            stated, extra = self._point(head + POINT_WORD, copied, relations, words, kw)
        emit(stated + GOAL_SUFFIX)
        return Decision(stated, Completion(text=stated, seconds=time.perf_counter() - t0 - extra.seconds).then(extra),
                        prefix)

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
            words = [w for w in words if find(w).name in named] or words
        return words

    def _says_several(self, instruction: str) -> bool:
        """Several goals, for the lead: a sequence word, or several objects named outside a
        two-object relation ("between the A and the B" is one goal)."""
        if SEQUENCE_WORDS.search(_plain(instruction)):
            return True
        return names_several_goals(instruction, self.session) and not set(cued_relations(instruction)) & set(TWO_OBJECTS)

    def _named_goal_left(self, instruction: str, reached: list[str]) -> bool:
        """A sequence word ("then", "after that") and an object the instruction names that no goal
        reached so far involves: the instruction itself says another goal follows."""
        if not SEQUENCE_WORDS.search(_plain(instruction)):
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

