"""`bench decide`, `bench calibrate`, `bench rescore`: the goal decision measured alone, a model's
calibration fitted, and recorded decisions re-made under a calibration (on the `bench` group)."""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from llmnav_local.cli.errors import INTERRUPTED, friendly
from llmnav_local.cli.outputs import check_out_dir
from llmnav_local.llm.config import EMBEDDED_MODEL


def decide(
    model: Annotated[str, typer.Option("--model", "-m", help="A models.toml name or a .gguf path.")] = EMBEDDED_MODEL,
    split: Annotated[str, typer.Option(help="dev (tune on it), calibration (fit the calibration on it) or test "
                                            "(sealed: run once, report it); homes (dev cases in the homes: rooms, shared names).")] = "dev",
    vocab: Annotated[str, typer.Option(help="Comma list: in (the benchmark's own families, words from the scene "
                                            "files), out (instructions/oov/: words not in the scene files).")] = "in,out",
    scene: Annotated[str, typer.Option("--scene", "-s", help="`all` or a comma list of scene names.")] = "all",
    families: Annotated[str, typer.Option(help="In-vocabulary families to decide.")] = "object,alias,implicit,spatial,multi,coordinates",
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for decisions.jsonl (rerunning resumes) and summary.md.")] = Path("runs/decide"),
    drive: Annotated[bool, typer.Option(help="Run the whole instruction in the simulator from the scene's robot "
                                             "start (robust planner): right goal and arrived, false successes.")] = False,
    progress: Annotated[bool, typer.Option(help="A line per decision on stderr.")] = True,
    user: Annotated[str, typer.Option(help="simulated: a person who knows each case's truth answers the robot's "
                                           "question (the offered truth, else \"neither\"), and the asking table "
                                           "is printed; none: the decision table only.")] = "simulated",
    all_terms: Annotated[bool, typer.Option("--all-terms", help="Score every meaning term, also those the "
                                            "calibration weighs 0 (for `bench calibrate`).")] = False,
    calibration: Annotated[Optional[Path], typer.Option(help="A calibration file (default: the model's own, "
                                                             "else calibration/default.json).")] = None,
    coverage: Annotated[Optional[float], typer.Option(help="The conformal coverage (default: the calibration's).")] = None,
) -> None:
    """The agent's first goal decision alone, no driving: right goal, the calibrated set, what a
    simulated person's answer makes of it, refusals of absent objects, for in-vocabulary and
    out-of-vocabulary instructions (one row per decision, with its trace)."""
    from llmnav_local.bench.decide import (IN_VOCAB, SPLITS, asking_summary, in_vocab_cases, oov_cases, run_decide,
                                           summary)
    from llmnav_local.bench.runner import resolve_scenes
    from llmnav_local.errors import UserError

    from llmnav_local.bench.oov import SPLITS as CASE_SPLITS

    if split not in CASE_SPLITS:
        raise UserError(f"--split must be one of {', '.join(CASE_SPLITS)}, got {split!r}")
    kinds = [v.strip() for v in vocab.split(",") if v.strip()]
    if not kinds or set(kinds) - {"in", "out"}:
        raise UserError(f"--vocab must be a comma list of in, out; got {vocab!r}")
    fams = tuple(f.strip() for f in families.split(",") if f.strip())
    if not fams or set(fams) - set(IN_VOCAB):
        raise UserError(f"--families must be a comma list of {', '.join(IN_VOCAB)}; got {families!r}")
    scenes = resolve_scenes(scene)
    check_out_dir(out, "--out")
    cases = []
    if user not in ("simulated", "none"):
        raise UserError(f"--user must be simulated or none, got {user!r}")
    cal = _calibration(calibration, coverage, model)
    if "in" in kinds and split == "dev":  # the calibration and test files hold in-vocabulary kinds of their own
        base = [s for s in scenes if s in ("kitchen", "living_room", "bedroom")] if scene == "all" else scenes
        cases += in_vocab_cases(split, base, fams, trials_dir=out / "trials")
    cases += [c for c in oov_cases(split, scenes) if c.vocab in kinds]
    rows = run_decide(out, model, cases, progress=progress, drive=drive, all_terms=all_terms, calibration=cal,
                      user=user)
    text = summary(rows) + ("\n\n" + asking_summary(rows) if user == "simulated" else "")
    (out / "summary.md").write_text(text + "\n", encoding="utf-8")
    typer.echo(text)


def _calibration(calibration: Optional[Path], coverage: Optional[float], model: str):
    """--calibration and --coverage as one calibration (None: the model's own, as the chooser loads it)."""
    from llmnav_local.errors import UserError

    cal = None
    if calibration is not None:
        from llmnav_local.agent.goal.calibrate import read_calibration

        cal = read_calibration(calibration)
    if coverage is not None:
        from llmnav_local.agent.goal.calibrate import load_calibration

        if not 0.0 < coverage < 1.0:
            raise UserError(f"--coverage must be between 0 and 1, got {coverage}")
        cal = (cal or load_calibration(_model_key(model))).with_coverage(coverage)
    return cal


def calibrate(
    rows: Annotated[Path, typer.Argument(help="decisions.jsonl of `bench decide --split calibration --all-terms`.")],
    model: Annotated[str, typer.Option("--model", "-m", help="The model whose rows to fit (a models.toml name).")],
    coverage: Annotated[float, typer.Option(help="The conformal coverage: the right goal is in the set at least "
                                                 "this often on cases like the calibration ones.")] = 0.9,
    terms: Annotated[Optional[str], typer.Option(help="Comma list of the meaning terms to weigh (default: every "
                                                      "term the rows scored; the fit may still weigh one 0).")] = None,
    write: Annotated[Optional[Path], typer.Option(help="Write the calibration here (default: "
                                                       "~/.config/llmnav-local/calibration/MODEL.json).")] = None,
    levels: Annotated[str, typer.Option(help="Coverage levels for the table (on the conformal half).")] = "0.8,0.85,0.9,0.95",
    search: Annotated[bool, typer.Option("--search-terms", help="Fit every subset of the terms and keep the cheapest "
                                                                "within 2 % of the best likelihood.")] = False,
    extra: Annotated[Optional[list[Path]], typer.Option("--fit-also", help="More rows (dev) for the fitting half "
                                                                          "only; never for the conformal threshold.")] = None,
) -> None:
    """Fit a model's goal calibration (term weights, grounders' bonuses, none bias, temperature on one
    half of the rows; the conformal threshold on the other) and print, per coverage level, what the
    decisions on the held-out half would have been: help rate, success after one question, silent wrong."""
    from llmnav_local.agent.goal.calibrate import USER_DIR, write_calibration
    from llmnav_local.bench.calibrate import coverage_table, fit, read_rows
    from llmnav_local.errors import UserError

    if not rows.is_file():
        raise UserError(f"no rows file {rows}")
    got = read_rows(rows, model)
    if not got:
        raise UserError(f"{rows} holds no rows of model {model!r}")
    chosen = tuple(t.strip() for t in terms.split(",") if t.strip()) if terms else None
    for path in extra or []:
        if not path.is_file():
            raise UserError(f"no rows file {path}")
        got += [dict(r, key="fit-only/" + r["key"]) for r in read_rows(path, model)]
    try:
        if search:
            from llmnav_local.bench.calibrate import search_terms

            chosen, table = search_terms(got, coverage, model)
            typer.echo("| terms | NLL (fitting half) | seconds (median, summed) | weights |\n|---|---|---|---|")
            for r in table:
                typer.echo(f"| {', '.join(r['terms'])} | {r['nll']} | {r['seconds']} | {r['weights']} |")
            typer.echo(f"chosen: {', '.join(chosen)}")
        cal, info = fit(got, coverage, model, chosen)
        lv = [float(v) for v in levels.split(",") if v.strip()]
    except ValueError as exc:
        raise UserError(str(exc)) from None
    typer.echo(f"fitted on {info['fit_n']} decisions (NLL {info['fit_nll']}), conformal on {info['conformal_n']}: "
               f"weights {cal.weights}, bonuses {cal.evidence}, none bias {cal.none_bias}, "
               f"temperature {cal.temperature}, q̂ {cal.qhat:.3f} at coverage {cal.coverage}")
    typer.echo(coverage_table(got, cal, lv))
    path = write or USER_DIR / f"{_model_key(model)}.json"
    write_calibration(path, cal)
    typer.secho(f"calibration: {path}", dim=True)


def rescore_cmd(
    rows: Annotated[Path, typer.Argument(help="decisions.jsonl of `bench decide` (rows keep their traces).")],
    model: Annotated[str, typer.Option("--model", "-m", help="The model whose rows to read.")],
    calibration: Annotated[Optional[Path], typer.Option(help="A calibration file (default: the model's own).")] = None,
    coverage: Annotated[Optional[float], typer.Option(help="The conformal coverage (default: the calibration's).")] = None,
) -> None:
    """The decisions of recorded rows re-made under a calibration, from their traces alone (no
    model): the asking table (success after one question, help rate, silent wrong, set size)."""
    from llmnav_local.agent.goal.calibrate import load_calibration, read_calibration
    from llmnav_local.bench.calibrate import read_rows, rescore
    from llmnav_local.bench.decide import asking_summary
    from llmnav_local.errors import UserError
    from llmnav_local.robotics.scene import load_scene

    if not rows.is_file():
        raise UserError(f"no rows file {rows}")
    cal = read_calibration(calibration) if calibration is not None else load_calibration(_model_key(model))
    if coverage is not None:
        if not 0.0 < coverage < 1.0:
            raise UserError(f"--coverage must be between 0 and 1, got {coverage}")
        cal = cal.with_coverage(coverage)
    got = read_rows(rows, model)
    if not got:
        raise UserError(f"{rows} holds no rows of model {model!r}")
    scenes: dict = {}
    redone = [rescore(r, cal, scenes.setdefault(r["scene"], load_scene(r["scene"]))) for r in got]
    typer.echo(f"calibration {cal.source} (coverage {cal.coverage}, q̂ {cal.qhat:.3f})")
    typer.echo(asking_summary(redone))


def decide_summary(
    rows: Annotated[Optional[Path], typer.Argument(help="decisions.jsonl of `bench decide` (not needed with "
                                                        "--rules-precision).")] = None,
    grouped: Annotated[bool, typer.Option("--grouped", help="The rows grouped by kind of instruction, one column "
                                                            "per model, then each model's refusals, coverage and "
                                                            "cost (as docs/results.md reports the test split).")] = False,
    rules_precision: Annotated[bool, typer.Option("--rules-precision", help="No rows: every dev and calibration "
                                                  "case through the real chooser with a model that answers "
                                                  "nothing; the cases decided anyway and how many are right.")] = False,
    model: Annotated[Optional[str], typer.Option("--model", "-m", help="Only this model's rows (default: "
                                                 "every model in the file).")] = None,
) -> None:
    """Tables of recorded goal decisions, from the rows alone (no model): by default the decision
    and asking tables `bench decide` printed; --grouped, --rules-precision as they say."""
    import tempfile

    from llmnav_local.bench import decide_summary as tables
    from llmnav_local.bench.decide import asking_summary, summary
    from llmnav_local.errors import UserError

    if grouped and rules_precision:
        raise UserError("--grouped and --rules-precision are two different tables: give one")
    if rules_precision:
        if rows is not None:
            raise UserError("--rules-precision decides the split's own cases; it reads no ROWS file")
        with tempfile.TemporaryDirectory(prefix="llmnav-rules-") as trials:  # the dev trials, drawn again
            typer.echo(tables.rules_precision(Path(trials)))
        return
    if rows is None:
        raise UserError("give the decisions.jsonl of `bench decide` (or --rules-precision, which needs none)")
    got = tables.read_rows(rows)
    if model is not None:
        got = [r for r in got if r.get("model") == model]
        if not got:
            raise UserError(f"{rows} holds no rows of model {model!r}")
    if grouped:
        typer.echo(tables.grouped_summary(got))
        return
    typer.echo(summary(got) + "\n\n" + asking_summary(got))


def _model_key(model: str) -> str:
    """What a model's calibration file is named by: its GGUF file's stem (as the loaded model names itself)."""
    from llmnav_local.llm.config import resolve_model

    path = resolve_model(model).path()
    return path.stem if path is not None else model


def register(group: typer.Typer) -> None:
    """Add `decide`, `calibrate`, `rescore`, `decide-summary`, `scaling` and `memory` to the `bench` group."""
    group.command("decide")(friendly(interrupted=INTERRUPTED)(decide))
    group.command("calibrate")(friendly(calibrate))
    group.command("rescore")(friendly(rescore_cmd))
    group.command("decide-summary")(friendly(decide_summary))
    from llmnav_local.cli import scaling  # the decision's cost against the room's size, a session's memory

    scaling.register(group)
