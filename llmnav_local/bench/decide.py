"""`bench decide`: the agent's first goal decision alone, no driving, on the benchmark's own
families (in-vocabulary: their words come from the scene files) and on the hand-written
out-of-vocabulary sets (`instructions/oov/{dev,test}.toml`: paraphrased needs, synonyms not in
`aliases`, absent objects, negations, typos). It is what the semantics work is measured by:
the drive after a right decision succeeds on nearly every reachable trial (Table 1), while a
wrong decision always fails, so "right goal" is the part that depends on the model.

Each decision is exactly the one `run` makes: the same prompt, the same chooser, warm KV cache.
Rows stream to `<out>/decisions.jsonl` (resumable), with every candidate's score.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from llmnav_local.bench.metrics import wilson_ci as wilson
from llmnav_local.bench.oov import load_cases

IN_VOCAB = ("object", "alias", "implicit", "spatial", "multi", "coordinates")
STRUCTURAL = ("spatial", "multi", "coordinates")
SPLITS = ("dev", "calibration", "test")
# the in-vocabulary tasks of a split: indices [first, first + per) of each (scene, family), the
# same tasks `bench --method agent` draws (seed 0); dev takes the first ten, test the next ten
IV_PER_SPLIT = 10


@dataclass
class DecisionCase:
    split: str
    scene: str
    vocab: str  # "in" (the benchmark's own families) | "out" (written without the scene files)
    kind: str  # family (in) or oov kind: paraphrase, synonym, absent, negation, typo
    text: str
    target: str  # object name, "none" (absent), "point X, Y", "seq: A | B" or "between: A | B"
    also: str = ""  # kind "two": the other object the words fit

    @property
    def key(self) -> str:
        return f"{self.split}/{self.scene}/{self.vocab}/{self.kind}/{self.text}"


def oov_cases(split: str, scenes: list[str] | None = None) -> list[DecisionCase]:
    """The split's written cases (bench.oov): in-vocabulary kinds (a home's included: its rooms and
    objects by their own names) are "in", the rest "out"."""
    from llmnav_local.bench.oov import HOME_KINDS, IN_KINDS

    return [DecisionCase(split, c.scene, "in" if c.kind in IN_KINDS + HOME_KINDS else "out", c.kind, c.text, c.target,
                         c.also)
            for c in load_cases(split) if scenes is None or c.scene in scenes]


def in_vocab_cases(split: str, scenes: list[str], families: tuple[str, ...] = IN_VOCAB, seed: int = 0,
                   trials_dir: Path | None = None, per: int = IV_PER_SPLIT) -> list[DecisionCase]:
    """The benchmark's own agent tasks of these families (seed 0 by default), split by index."""
    from llmnav_local.bench.instructions import TaskBuilder, load_families
    from llmnav_local.bench.reference import ReferencePlanner
    from llmnav_local.bench.trialset import load_or_generate
    from llmnav_local.robotics.grid import DEFAULT_INFLATION_M, build_occupancy
    from llmnav_local.robotics.scene import load_scene

    first = SPLITS.index(split) * per
    fams = load_families()
    out = []
    for name in scenes:
        scene = load_scene(name)
        grid = build_occupancy(scene)
        ref = ReferencePlanner(scene, radius_m=DEFAULT_INFLATION_M)
        st = load_or_generate(scene, seed, trials_dir, grid=grid, ref=ref)
        builder = TaskBuilder(scene, st, grid, ref)
        for fam in families:
            if fam not in fams:
                continue
            for task in builder.build(fams[fam], first + per)[first:]:
                out.append(DecisionCase(split, name, "in", fam, task.instruction, _truth(task)))
    return out


def _truth(task) -> str:
    g = task.goals
    if task.kind in ("object", "alias", "implicit", "multi"):
        return g[0]["object"]
    x, y = g[0]["xy"]
    return f"point {x:g}, {y:g}"


def judge(case: DecisionCase, stated: str | None, absent: bool, scene, plan: list[str] | None = None) -> bool:
    """Is the decision the task's own goal (and, for a sequence, the later goals in order)?"""
    if case.target == "none":
        return absent
    if absent or stated is None:
        return False
    if case.target.startswith("seq:"):
        from llmnav_local.bench.oov import target_objects

        said = [stated] + list(plan or [])
        found = [scene.find(s) for s in said]
        return [o.name if o else s for o, s in zip(found, said)] == target_objects(case.target)
    if case.target.startswith("between:"):
        from llmnav_local.bench.oov import target_objects
        from llmnav_local.robotics.relations import relation_point

        a, b = (scene.find(n) for n in target_objects(case.target))
        xy = _stated_point(stated, scene)
        return xy is not None and math.dist(xy, relation_point("between", a, b, viewer_xy=(0.0, 0.0))) <= 0.05
    if case.target.startswith("room:"):
        xy = _stated_point(stated, scene)
        room = scene.room_at(*xy) if xy is not None else None
        return room is not None and room.name == case.target[len("room:"):].strip()
    if not case.target.startswith("point "):
        obj = scene.find(stated)
        return obj is not None and scene.label(obj) == case.target
    tx, ty = (float(v) for v in case.target[len("point "):].split(","))
    xy = _stated_point(stated, scene)
    return xy is not None and math.dist(xy, (tx, ty)) <= 0.05


def _stated_point(stated: str, scene) -> tuple[float, float] | None:
    from llmnav_local.robotics.goals import split_goal
    from llmnav_local.robotics.relations import relation_point, split_relation

    text = stated[len("point "):] if stated.startswith("point ") else stated
    rel = split_relation(text)
    if rel is not None:
        name, a, b = rel
        oa, ob = scene.find(a), scene.find(b) if b else None
        if oa is None or (name == "between" and ob is None):
            return None
        return relation_point(name, oa, ob, viewer_xy=(0.0, 0.0))
    return split_goal(text)[1]


class Decider:
    """One model, one Agent per scene, kept warm: the first decision of each instruction; with
    `drive`, the whole run in the simulator from the scene's robot start (the real loop, the
    robust planner), so "right goal and arrived" and false successes are measured too."""

    def __init__(self, model, config, drive: bool = False, all_terms: bool = False, calibration=None,
                 user: str = "simulated"):
        self.model, self.config, self.drive, self.agents, self.navs = model, config, drive, {}, {}
        self.user = user  # with `drive`: "simulated" answers the robot's question from the truth; "none": nobody
        self.all_terms, self.calibration = all_terms, calibration  # None: the model's own calibration

    def close(self) -> None:
        for nav in self.navs.values():
            nav.close()
        self.navs.clear()

    def _agent(self, scene_name: str):
        from llmnav_local.agent.loop import Agent
        from llmnav_local.agent.session import Session
        from llmnav_local.robotics.scene import load_scene

        if scene_name not in self.agents:
            scene = load_scene(scene_name)
            world = None
            if self.drive:
                from llmnav_local.sim.navigate import Navigator

                self.navs[scene_name] = Navigator(scene)
                world = self.navs[scene_name].world
            agent = Agent(self.model, Session(scene, world), self.config)
            if self.all_terms or self.calibration is not None:
                from llmnav_local.agent.goals import GoalChooser

                agent.chooser = GoalChooser(self.model, agent.session, self.config.guard, self.config.rank_goals,
                                            calibration=self.calibration, all_terms=self.all_terms)
            self.agents[scene_name] = agent
        return self.agents[scene_name]

    def __call__(self, case: DecisionCase) -> dict:
        agent = self._agent(case.scene)
        scene = agent.session.scene
        t0 = time.perf_counter()
        if self.drive:
            return self._run(agent, case, t0)
        d, spent = agent.decide_goal(case.text)
        seconds = spent.pop("seconds")
        spent["offered"] = d.offered
        spent["part"] = d.part
        for key in ("interpretation", "use", "kind_of", "trace"):
            if getattr(d, key) is not None:
                spent[key] = getattr(d, key)
        row = self._row(case, scene, d.stated, d.absent, d.unsure, d.candidates, t0, plan=d.plan, **spent)
        row["seconds"] = round(seconds, 3)
        return row | simulated_user(row)

    def _row(self, case, scene, stated, absent, unsure, candidates, t0, plan=None, **extra) -> dict:
        obj = scene.find(stated) if stated else None
        if plan is not None:
            extra["plan"] = plan
        return {**asdict(case), "key": case.key, "stated": stated, "object": obj.name if obj else None,
                "absent": absent, "unsure": list(unsure) if unsure else None,
                "right": judge(case, stated, absent, scene, plan),
                "candidates": [[c, v] for c, v in candidates] if candidates else None,
                "seconds": round(time.perf_counter() - t0, 3), **extra}

    def _run(self, agent, case: DecisionCase, t0: float) -> dict:
        import math as _math

        from llmnav_local.agent.loop import Agent
        from llmnav_local.agent.session import Session

        x, y, yaw_deg = agent.session.scene.robot_start
        agent.session.world.reset_pose(x, y, _math.radians(yaw_deg))
        asked: list[list[str]] = []
        truth = _truth_first(case.target)

        def person(question: str, options: list[str]) -> str:
            """A person who knows the case's truth: its name when offered, else "neither"."""
            asked.append(list(options))
            return truth if truth != "none" and truth in options else "neither"

        scene = agent.session.scene
        agent = Agent(self.model, Session(scene, agent.session.world), self.config,  # as a bench trial
                      ask=person if self.user == "simulated" else None, calibration=self.calibration)
        res = agent.run(case.text)
        first = res.decisions[0] if res.decisions else None
        stated = res.goals[0]["label"] if res.goals else (first or {}).get("stated")
        plan = [g["label"] for g in res.goals[1:]]
        row = self._row(case, scene, stated, res.absent, res.unsure, first["candidates"] if first else None, t0,
                        plan=plan)
        done = res.absent if case.target == "none" else (row["right"] and res.arrived)
        row.update(arrived=res.arrived, done=done, false_success=res.arrived and not row["right"],
                   stop=res.stop, result=res.result, model_s=round(res.model_s, 3), offered=asked[0] if asked else None,
                   asked=bool(asked), success=done, silent_wrong=not asked and res.arrived and not row["right"],
                   wrong_refusal=not asked and res.absent and case.target != "none",
                   set_size=len(asked[0]) if asked else 1, covered=None)
        return row


def run_decide(out: Path, model_name: str, cases: list[DecisionCase], progress: bool = True,
               model=None, config=None, drive: bool = False, all_terms: bool = False,
               calibration=None, user: str = "simulated") -> list[dict]:
    """Decide every case not yet in <out>/decisions.jsonl; returns all rows of these cases."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "decisions.jsonl"
    rows = {}
    if path.exists():
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue  # a torn last line of a killed run: decided again
            if r.get("model") == model_name and ("done" in r) == drive:
                rows[r["key"]] = r
    todo = [c for c in cases if c.key not in rows]
    if todo:
        if model is None:
            from llmnav_local.agent.config import agent_config
            from llmnav_local.llm.config import resolve_model
            from llmnav_local.llm.load import load_model

            spec = resolve_model(model_name)
            model, config = load_model(spec), agent_config(spec)
        decide = Decider(model, config, drive=drive, all_terms=all_terms, calibration=calibration, user=user)
        todo.sort(key=lambda c: c.scene)  # one scene's prompt at a time stays warm
        with path.open("a", encoding="utf-8") as f, _closing(decide):
            for n, case in enumerate(todo, 1):
                row = decide(case) | {"model": model_name}
                f.write(json.dumps(row, ensure_ascii=False) + "\n")
                f.flush()
                rows[row["key"]] = row
                if progress:
                    mark = "right" if row["right"] else "WRONG"
                    if row.get("offered"):
                        mark += f", asks {' / '.join(row['offered'])}"
                    if drive:
                        mark += ", done" if row["done"] else ", not done"
                    print(f"[{n}/{len(todo)}] {case.scene} {case.vocab}/{case.kind}: {case.text[:48]!r} -> "
                          f"{'(none)' if row['absent'] else row['stated']} [{mark}, truth {case.target}] "
                          f"{row['seconds']:.1f} s", file=sys.stderr, flush=True)
    return [rows[c.key] for c in cases if c.key in rows]


class _closing:
    def __init__(self, thing):
        self.thing = thing

    def __enter__(self):
        return self.thing

    def __exit__(self, *exc):
        self.thing.close()


def summary(rows: list[dict]) -> str:
    """The decision table: per vocabulary and kind, right goal with a 95 % Wilson interval, and
    the refusals: correct ones on absent objects, false ones elsewhere."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["model"], r["split"], r["vocab"], r["kind"]), []).append(r)
    driven = bool(rows) and all("done" in r for r in rows)
    lines = ["| model | split | vocabulary | kind | n | right goal | refused | unsure | median s |"
             + (" right goal and arrived (or refused) | false successes |" if driven else ""),
             "|---|---|---|---|---|---|---|---|---|" + ("---|---|" if driven else "")]
    order = {k: i for i, k in enumerate(IN_VOCAB + ("paraphrase", "synonym", "typo", "negation", "absent"))}
    for key in sorted(groups, key=lambda k: (k[0], k[1], k[2] != "in", order.get(k[3], 99), k[3])):
        g = groups[key]
        n, right = len(g), sum(r["right"] for r in g)
        lo, hi = wilson(right, n)
        secs = sorted(r["seconds"] for r in g)
        lines.append(f"| {key[0]} | {key[1]} | {'in' if key[2] == 'in' else 'out of'} | {key[3]} | {n} | "
                     f"{right}/{n} = {right / n:.2f} ({lo:.2f}-{hi:.2f}) | {sum(r['absent'] for r in g)} | "
                     f"{sum(bool(r['unsure']) for r in g)} | {secs[len(secs) // 2]:.2f} |"
                     + (f" {sum(r['done'] for r in g)}/{n} | {sum(r['false_success'] for r in g)} |" if driven else ""))
    for (model, split, vocab) in sorted({k[:3] for k in groups}):
        g = [r for k, v in groups.items() if k[:3] == (model, split, vocab) for r in v]
        pos = [r for r in g if r["target"] != "none"]
        n, right = len(pos), sum(r["right"] for r in pos)
        fr = sum(r["absent"] for r in pos)
        lines.append(f"| {model} | {split} | {'in' if vocab == 'in' else 'out of'} | all present | {n} | "
                     f"{right}/{n} = {right / max(n, 1):.2f} | false refusals {fr}/{n} | | |")
    return "\n".join(lines)


def _truth_first(target: str) -> str:
    from llmnav_local.bench.oov import target_objects

    names = target_objects(target)
    return names[0] if names else "none"


def simulated_user(row: dict) -> dict:
    """The decision after at most one question, answered by a person who knows the case's truth:
    the truth's name when it is offered, "neither" when it is not (the robot then drives nowhere).
    Also: whether it drove to a wrong goal without asking (silent wrong), refused an object that
    is here without asking (wrong refusal), its set's size and whether the set held the truth."""
    target, offered, part = row["target"], row.get("offered"), row.get("part") or 0
    first = _truth_first(target) if not part else _truth_of_part(target, part)
    trace = row.get("trace") or {}
    chosen = trace.get("set")
    if chosen is None and trace.get("parts"):
        chosen = (trace["parts"][part] or {}).get("set")
    covered = (first in chosen) if chosen is not None and not target.startswith("between:") else None
    asked = bool(offered)
    if asked:
        if target == "none":
            success = True  # "neither": nothing is driven to
        elif first in offered:
            success = True if not target.startswith("seq:") else _rest_right(row, part, first)
        else:
            success = False
        return {"asked": True, "success": success, "silent_wrong": False, "wrong_refusal": False,
                "set_size": len(chosen) if chosen else len(offered), "covered": covered}
    right = bool(row["right"])
    return {"asked": False, "success": right, "silent_wrong": not right and not row["absent"],
            "wrong_refusal": bool(row["absent"]) and target != "none",
            "set_size": len(chosen) if chosen else 1, "covered": covered}


def _truth_of_part(target: str, part: int) -> str:
    from llmnav_local.bench.oov import target_objects

    names = target_objects(target)
    return names[part] if part < len(names) else "none"


def _rest_right(row: dict, part: int = 0, answer: str | None = None) -> bool:
    """After the person's answer about goal `part`, are all the goals the truth, in order?"""
    from llmnav_local.bench.oov import target_objects

    goals = [row.get("object") or row.get("stated")] + list(row.get("plan") or [])
    if answer is not None and part < len(goals):
        goals[part] = answer
    return goals == target_objects(row["target"])


def asking_summary(rows: list[dict]) -> str:
    """Per model, split, vocabulary and kind: success after at most one question, help rate,
    silent wrong, wrong refusals, mean set size and empirical coverage (bench decide --user simulated)."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        r = r if "success" in r else r | simulated_user(r)
        groups.setdefault((r["model"], r["split"], r["vocab"], r["kind"]), []).append(r)
        groups.setdefault((r["model"], r["split"], r["vocab"], "all"), []).append(r)
    lines = ["| model | split | vocabulary | kind | n | success (≤ 1 question) | help rate | silent wrong | "
             "wrong refusals | mean set | coverage | median s |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key in sorted(groups, key=lambda k: (k[0], k[1], k[2] != "in", k[3] == "all", k[3])):
        g = groups[key]
        n = len(g)
        ok, asked = sum(r["success"] for r in g), sum(r["asked"] for r in g)
        lo, hi = wilson(ok, n)
        cov = [r["covered"] for r in g if r["covered"] is not None]
        secs = sorted(r["seconds"] for r in g)
        present = [r for r in g if r["target"] != "none"]
        lines.append(f"| {key[0]} | {key[1]} | {'in' if key[2] == 'in' else 'out of'} | {key[3]} | {n} | "
                     f"{ok}/{n} = {ok / n:.2f} ({lo:.2f}-{hi:.2f}) | {asked / n:.2f} | "
                     f"{sum(r['silent_wrong'] for r in g) / n:.2f} | "
                     f"{sum(r['wrong_refusal'] for r in present)}/{len(present)} | "
                     f"{sum(r['set_size'] for r in g) / n:.2f} | "
                     f"{(sum(cov) / len(cov)) if cov else float('nan'):.2f} ({len(cov)}) | {secs[len(secs) // 2]:.2f} |")
    return "\n".join(lines)
