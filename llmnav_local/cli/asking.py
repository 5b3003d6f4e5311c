"""What `run` and `chat` say about a run, and how `chat` asks a person which goal was meant."""
from __future__ import annotations

import typer

ASK_HINT = {"run": " (`chat` asks which one was meant)", "chat": " (`chat --ask` asks which one was meant)",
            "asked": ""}
EXIT_UNSURE = 3  # `run`: the calibrated set held several goals and nobody was asked; nothing was driven


def ask_person(question: str, options: list[str]) -> str | None:
    """chat: the goal decision's set held several candidates. The person answers as they like: a
    number, a name, other words, "neither", or a new instruction (agent.answers reads it)."""
    typer.echo()
    numbered = ", ".join(f"{i} = {'not here' if o == 'none' else o}" for i, o in enumerate(options, 1))
    try:
        answer = input(f"robot> {question} ({numbered}) ").strip()
    except EOFError:
        return None
    return answer or None


def report(res, asking: str = "run") -> None:
    """The run's outcome. `asking`: what the unsure line may suggest, "run" (a one-shot run),
    "chat" (a chat that does not ask, its input not a terminal) or "asked" (the person was asked)."""
    ok = res.completed and res.arrived
    colour = typer.colors.GREEN if ok else typer.colors.YELLOW
    said = res.result or "(no result message)"
    typer.secho("\n" + (said if said.startswith(res.stop + ":") else f"{res.stop}: {said}"), fg=colour, bold=True)
    offered = res.offered
    if res.stop == "unsure":
        typer.secho("  nothing was driven: " + ("name the one you meant" if asking == "chat" else
                    "say which one (`chat` asks), or rerun with --best-guess"), fg=typer.colors.YELLOW)
    elif offered and not res.absent and asking != "asked":
        said = " or ".join(f"the {o}" for o in offered if o != "none") + (" (or nothing here)" if "none" in offered else "")
        typer.secho(f"  unsure: {said}; it went with the goal above{ASK_HINT[asking]}", fg=typer.colors.YELLOW)
    typer.secho(f"  {len(res.steps)} steps, {res.tokens} tokens evaluated, {res.model_s:.1f} s in the model", dim=True)
    if res.drives:
        d = res.drives[-1]
        typer.secho(f"  robot at ({d['final_pose']['x']:.2f}, {d['final_pose']['y']:.2f}), "
                    f"{d['distance_to_goal_m']:.2f} m from the goal, arrived: {d['arrived']}", dim=True)
