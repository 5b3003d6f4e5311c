"""`llmnav-local lexicon`: where the lexicon of grounding by kind is read from, and what the step
makes of an instruction in a scene (the same functions the goal chooser uses)."""
from __future__ import annotations

from typing import Annotated, Optional

import typer

from llmnav_local.cli.errors import friendly
from llmnav_local.cli.options import SceneOpt


@friendly
def lexicon(
    text: Annotated[Optional[str], typer.Argument(
        help="An instruction (\"Go to the tallboy.\"): what the lexicon makes of it in the scene.")] = None,
    scene: SceneOpt = "living_room",
) -> None:
    """What grounding by kind (WordNet 3.0, offline) makes of an instruction, and where it is read.

    For each phrase the instruction refers to: its common sense and definition, and the room's
    objects it is, or is a kind of. Exit 1 when no lexicon is installed."""
    from llmnav_local.agent.goal_text import objects_by_use, objects_named_in
    from llmnav_local.agent.kinds import KIND_DEPTH, KindGrounder, object_senses, phrase_kinds, referring_phrases
    from llmnav_local.agent.language import load_language
    from llmnav_local.agent.lexicon import ENV, load_lexicon
    from llmnav_local.robotics.scene import load_scene

    lx = load_lexicon()
    if lx is None:
        typer.echo(f"no lexicon: grounding by kind is off ({ENV}=none, or WordNet is not installed:"
                   " pip install 'llmnav-local[lexicon]', or bash scripts/setup.sh)")
        raise typer.Exit(1)
    typer.echo(f"lexicon: WordNet noun database at {lx.folder} (choose another with {ENV}=FOLDER, off with {ENV}=none)")
    if text is None:
        return
    room, lang = load_scene(scene), load_language()
    typer.echo(f"in {room.name}: {text!r}")
    named = objects_named_in(text, room)
    if named:
        typer.echo(f"  names {', '.join(sorted(named))}: decided by name, not by kind")
    used = objects_by_use(text, room)
    if used and not named:
        typer.echo(f"  says the use of {', '.join(f'{o} ({u!r})' for o, u in used.items())}: grounding by use comes first")
    grounder = KindGrounder(room, lang, lx)
    if not grounder.usable():
        typer.echo(f"  the language file {lang.name!r} has no determiners or no kind lead: grounding by kind is off")
        return
    senses = object_senses(room, lx)
    for phrase in referring_phrases(text, lang, lx):
        sense = lx.common_sense(phrase)
        if sense is None:
            typer.echo(f"  {phrase}: only named things (no kind of thing)")
            continue
        typer.echo(f"  {phrase}: {', '.join(lx.words(sense)[:4])} - {lx.gloss(sense)[:100]}")
        mine = phrase_kinds(phrase, senses, lx)
        for name, kind in sorted(mine.items(), key=lambda kv: kv[1].steps):
            how = "the same sense" if kind.steps == 0 else f"a kind of it, {kind.steps} step{'s' * (kind.steps > 1)} up"
            typer.echo(f"      the {name}: {kind.word!r} ({how})")
        if not mine:
            typer.echo(f"      no object of the room within {KIND_DEPTH} steps")
    if named or used:
        return
    found = grounder.nearest(text)
    typer.echo(f"  -> the {found[0]} (grounded by kind; no model asked)" if found else
               "  -> not grounded by kind (no object, or several as near): the model's meaning step decides")
