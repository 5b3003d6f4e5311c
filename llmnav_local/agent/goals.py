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

import time
from dataclasses import replace

from llmnav_local.agent.goal.calibrate import NONE, Calibration, load_calibration
from llmnav_local.agent.goal.by_room import room_decision
from llmnav_local.agent.goal.chooser import MeaningDecider
from llmnav_local.agent.goal.reading import Reading, read
from llmnav_local.agent.grammar import (FINISHED, GOAL_PREFIX, GOAL_SUFFIX, POINT_WORD, finish_grammar,
                                        goal_grammar, goal_words, point_grammar)
from llmnav_local.agent.goal_text import (_plain, cued_relations, instruction_point, involved_objects,
                                          named_objects, names_several_goals, objects_in_said_order,
                                          objects_named_in, says_sequence)
from llmnav_local.agent.grounding import Decision
from llmnav_local.agent.kinds import KindGrounder
from llmnav_local.agent.language import ENGLISH, Language, load_language
from llmnav_local.agent.lexicon import Lexicon
from llmnav_local.agent.navtools import arrived_at
from llmnav_local.agent.session import Session
from llmnav_local.llm.base import Completion
from llmnav_local.robotics.relations import TWO_OBJECTS
from llmnav_local.robotics.scene import normalize_word

FIRST_GOAL = ENGLISH.lead("first_goal")  # ranked, for an instruction that names several goals
NEXT_GOAL = ENGLISH.lead("next_goal")  # ranked, after an arrival


class GoalChooser:
    """Decides the stated goal of a "goal" turn with the model (ranked when it can score).
    `calibration`: the meaning decision's weights, temperature and conformal threshold (default:
    the model's own file, agent.goal.calibrate); `all_terms`: score every meaning term (fitting)."""

    def __init__(self, model, session: Session, guard: bool, rank: bool = True,
                 calibration: Calibration | None = None, lang: Language | None = None,
                 lexicon: Lexicon | None | str = "auto", all_terms: bool = False, prior: float = 1.0):
        self.model, self.session, self.guard = model, session, guard
        self.rank = rank and getattr(model, "supports_scoring", False)
        self.lang = lang or load_language()
        self.calibration = calibration or load_calibration(getattr(model, "name", "default"))
        # grounding by kind; its lexicon ("auto": the installed one; None: off) opens when first
        # needed, so an instruction that names its object never waits for it
        self.kinds = KindGrounder(session.scene, self.lang, lexicon)
        self.meaning = MeaningDecider(model, session.scene, self.lang, self.kinds, self.calibration, all_terms,
                                      prior)
        self.considered: list[list[str]] = []  # the candidate words of each goal decision, in order
        self.reading: Reading | None = None  # the instruction being decided, read once
        self.plan: list[str] | None = None  # the later goals an instruction's parts said, in order

    def set_calibration(self, calibration: Calibration) -> None:
        self.calibration = self.meaning.cal = calibration

    def read(self, instruction: str) -> Reading:
        if self.reading is None or self.reading.text != instruction:
            self.reading = read(instruction, self.session.scene, self.lang)
            self.plan = None
        return self.reading

    def first(self, prompt: str, instruction: str, reached: list[str], kw: dict) -> Decision:
        """Complete "<thinking>Goal: the " (the prompt ends before it). Ranked with the guard, an
        instruction that names several goals reads "First goal: the ", a later goal "Next goal:
        the ": the order is said where the model chooses."""
        emit = kw["on_text"]
        reading = self.read(instruction)
        instruction = reading.said  # after a correction ("the bed, no wait, the desk"): what is wanted
        prefix = GOAL_PREFIX
        if self.rank and self.guard:
            prefix = NEXT_GOAL if reached else FIRST_GOAL if self._says_several(instruction) else prefix
        t0 = time.perf_counter()
        if self.rank and self.guard and not reached:
            decided = self._by_pipeline(prompt, reading, t0, emit)
            if decided is not None:
                return decided
        emit(prefix)
        head = prompt + prefix
        if not self.rank:
            out = self.model.complete(head, goal_grammar(self.session), **dict(kw, on_text=None))
            stated = out.text[: -len(GOAL_SUFFIX)] if out.text.endswith(GOAL_SUFFIX) else out.text.strip()
            emit(stated + GOAL_SUFFIX)
            return Decision(stated, out)
        words = self._candidates(reached, instruction)
        self.considered.append(list(words))
        copied = reading.point if self.guard else None
        if copied is not None and POINT_WORD + copied in reached:
            copied = None
        relations = list(reading.relations)
        point = copied is not None or bool(relations) or not self.guard
        named = reading.named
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

    def _by_pipeline(self, prompt: str, reading: Reading, t0: float, emit) -> Decision | None:
        """A first goal by structure (a sequence part by part, the two sides of "between") or, when
        the instruction names nothing of the room, by the calibrated meaning decision; None: the
        turn's own ranking decides."""
        decided = (room_decision(self.session, self.lang, reading, t0) or self._by_parts(prompt, reading, t0)
                   or self._by_pair(prompt, reading, t0))
        if decided is None and self._names_nothing(reading):
            words = self._object_words(self._candidates([], reading.said))
            decided = self.meaning.decide(prompt, reading, words, t0)
        if decided is None:
            return None
        if decided.offered and decided.stated:  # a person may be asked first: the loop says the goal once settled
            decided.completion = replace(decided.completion, text="")
        else:
            emit(decided.prefix + (decided.stated + GOAL_SUFFIX if decided.stated else "</thinking>\n"))
        return decided

    def _part_goal(self, prompt: str, reading: Reading, part: str, t0: float, besides: set[str] = frozenset()):
        """One part of an instruction (a goal of a sequence, one side of "between"), grounded by the
        same decision as a whole instruction: the one object it names, else the meaning decision
        on the part's words. None: it names several objects, a point or a relation."""
        if self.lang.cued_relations(part) or instruction_point(part) is not None:
            return None
        named = objects_named_in(part, self.session.scene)
        if len(named) == 1 and not self.lang.has_negation(part):  # a name decides, whatever came before
            return next(iter(named)), None
        named = named - besides
        words = {n: w for n, w in self._object_words(self._candidates([], "")).items() if n not in besides}
        if named and not self.lang.has_negation(part):  # several named ("the bath stool"): which of them
            words = {n: w for n, w in words.items() if n in named}
        d = self.meaning.decide(prompt, reading, words, t0, said=part)
        if d is None or d.stated is None:
            return None
        return self.session.scene.find(d.stated).name, d

    def _by_parts(self, prompt: str, reading: Reading, t0: float) -> Decision | None:
        """A sequence said in order ("something cold, then the comfy seat") whose parts do not all
        name their object: each part grounded by the same decision, then the goals in that order."""
        if not reading.in_order or len(reading.parts) < 2:
            return None
        named = [objects_named_in(p, self.session.scene) for p in reading.parts]
        if all(len(n) == 1 for n in named):
            return None  # every part names its object: grounding by name, as any instruction
        goals, traces, first, unsure = [], [], None, None
        for k, part in enumerate(reading.parts):
            # a part said in other words is none of the objects the other parts name, nor the goal
            # just planned (a person names each goal once, and does not ask to stay)
            others = set().union(*(n for i, n in enumerate(named) if i != k))
            got = self._part_goal(prompt, reading, part, t0, besides=set(goals[-1:]) | others)
            if got is None:
                return None
            goals.append(got[0])
            traces.append(got[1].trace if got[1] is not None else {"said": part, "named": got[0]})
            first = first or (got[1] if got[1] is not None and k == 0 else None)
            if unsure is None and got[1] is not None and got[1].offered:
                unsure = (k, got[1].offered)  # the first part it is unsure of is the one asked about
        spent = Completion(text=goals[0], seconds=time.perf_counter() - t0)
        self.plan = list(goals[1:])
        return Decision(goals[0], spent, FIRST_GOAL, later=GOAL_PREFIX, plan=goals[1:],
                        offered=unsure[1] if unsure else None, part=unsure[0] if unsure else 0,
                        candidates=first.candidates if first is not None else None,
                        trace={"parts": traces, "reading": reading.as_dict()})

    def _by_pair(self, prompt: str, reading: Reading, t0: float) -> Decision | None:
        """"Between the A and the B" where a side does not name its object ("halfway between the
        telly and the couch"): each side grounded by the same decision, the point between them."""
        if reading.pair is None or reading.point is not None:
            return None
        scene = self.session.scene
        if all(len(objects_named_in(p, scene)) == 1 for p in reading.pair):
            return None  # both named: only which words is ranked, as before
        first = self._part_goal(prompt, reading, reading.pair[0], t0)
        if first is None:
            return None
        second = self._part_goal(prompt, reading, reading.pair[1], t0, besides={first[0]})
        if second is None:
            return None
        stated = f"{POINT_WORD}between the {first[0]} and the {second[0]}"
        traces = [g[1].trace if g[1] is not None else {"named": g[0]} for g in (first, second)]
        return Decision(stated, Completion(text=stated, seconds=time.perf_counter() - t0), GOAL_PREFIX,
                        trace={"pair": traces, "reading": reading.as_dict()})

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

    def _object_words(self, words: list[str]) -> dict[str, str]:
        """The candidates' objects, in order: object name -> its first candidate word."""
        find, names = self.session.scene.find, {}
        for w in words:
            names.setdefault(find(w).name, w)
        return names

    def answer(self, decision: Decision, choice: str | None) -> Decision:
        """The decision after a person's answer to "The A or the B?": `choice` is one of the
        offered objects (drive there), "none" (nothing here: refuse), or None (no answer: the
        best guess stands, said to be unsure)."""
        if choice is None or not decision.offered:
            return decision
        if choice == NONE:
            return Decision(None, decision.completion, decision.prefix, absent=True, candidates=decision.candidates,
                            offered=decision.offered, trace=decision.trace, interpretation=decision.interpretation)
        find, option = self.session.scene.find, (lambda n: self.lang.lead("meaning_option", object=n))
        if decision.stated is None or find(choice) is None:
            return decision
        if decision.part and decision.plan:  # the answer is about a later goal of the sequence
            plan = list(decision.plan)
            plan[decision.part - 1] = find(choice).name
            self.plan = list(plan)
            return replace(decision, plan=plan, offered=None, unsure=None)
        tail = option(find(decision.stated).name) + self.lang.lead("need_goal")
        lead = decision.prefix[: -len(tail)] if decision.prefix.endswith(tail) else decision.prefix
        return Decision(choice, decision.completion, lead + option(find(choice).name) + self.lang.lead("need_goal"),
                        later=decision.later, candidates=decision.candidates, interpretation=decision.interpretation,
                        trace=decision.trace, plan=decision.plan)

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

    def _names_nothing(self, reading: Reading) -> bool:
        """No point (two numbers), no relation cue, and no object named, or only named in a
        negation ("somewhere to sit that isn't the sofa"): what is meant is for the meaning
        decision, which reads the whole instruction."""
        if reading.point is not None or reading.relations:
            return False
        return not reading.named or reading.negation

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
        if self.plan is not None and self.reading is not None and self.reading.text == instruction:
            return self._planned_next(kw)
        instruction = self.read(instruction).said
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

    def _planned_next(self, kw: dict) -> Decision:
        """The next goal of a sequence decided part by part, or all goals reached."""
        if not self.plan:
            self.plan = None
            return Decision(None, Completion.empty())
        stated = self.plan.pop(0)
        kw["on_text"](NEXT_GOAL + stated + GOAL_SUFFIX)
        return Decision(stated, Completion(text=stated), NEXT_GOAL)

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
