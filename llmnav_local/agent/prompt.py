"""The system prompt: prompts/system.md with the tool section generated from the registry."""
from __future__ import annotations

import re
from string import Template

from llmnav_local.robotics.control import HUSKY_MAX_SPEED_MPS
from llmnav_local.robotics.grid import DEFAULT_RESOLUTION_M
from llmnav_local.paths import data_path
from llmnav_local.robotics.scene import Scene
from llmnav_local.agent.navtools import ROBOT_ID, registry as default_registry
from llmnav_local.agent.registry import NO_DEFAULT, Registry

_KIND_TEXT = {
    "number": "number", "integer": "whole number", "text": "text", "robot_id": f"robot id ({ROBOT_ID})",
    "object": "object name from the scene", "goal": "object name from the scene, or \"x, y\" in metres",
    "map_id": "map id from create_grid_map", "path_id": "path id from plan_global_path",
}

THINKING_RULES = {
    "off": "Write only the tool call, nothing else.",
    "free": "You may first write your reasoning inside <thinking>...</thinking> (short), then the tool call.",
    "goal": "First state the goal inside <thinking>Goal: the ...</thinking>, then write the tool call.",
}


def tool_section(reg: Registry | None = None) -> str:
    """One block per tool: name, description, parameters with kind, default and limits."""
    reg = reg or default_registry
    blocks = []
    for tool in reg:
        lines = [f"## {tool.name}", tool.description]
        if not tool.params:
            lines.append("Parameters: none.")
        for p in tool.params:
            s = p.spec
            bits = [_KIND_TEXT.get(s.kind, s.kind)]
            if s.minimum is not None:
                bits.append(f"{s.minimum} to {s.maximum}")
            bits.append("required" if p.default is NO_DEFAULT else f"default {p.default}")
            lines.append(f"- {p.name} ({', '.join(bits)}): {s.description}")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


ROOM_SECTION = "<room>"  # the template's last section: everything before it is the same in every room


def shared_part(system: str) -> str:
    """The part of a system prompt that does not depend on the room (rules, tools, protocol,
    example): the text before its room section; "" when it has none (a template of one's own)."""
    at = system.find(ROOM_SECTION)
    return system[:at] if at > 0 else ""


def system_prompt(scene: Scene, reasoning: str = "off", reg: Registry | None = None,
                  template: str = "system.md") -> str:
    """The full system prompt; byte-identical for the same scene, reasoning mode and registry."""
    text = data_path("prompts").joinpath(template).read_text(encoding="utf-8")
    xmin, ymin, xmax, ymax = scene.bounds
    return Template(text).substitute(
        scene_title=scene.title.lower(), tools=tool_section(reg), thinking_rule=THINKING_RULES[reasoning],
        resolution=DEFAULT_RESOLUTION_M, robot_id=ROBOT_ID, max_speed=HUSKY_MAX_SPEED_MPS,
        x_min=xmin, x_max=xmax, y_min=ymin, y_max=ymax,
        objects=object_listing(scene),
    ).strip() + "\n"


COMPACT_ABOVE = 12  # objects: a room up to this size keeps the listing its calibration was fitted on


def object_listing(scene: Scene) -> str:
    """The room's objects as the system prompt lists them. Up to COMPACT_ABOVE objects: each name
    with up to three of its uses (the goal decision's calibration was fitted on this text). A larger
    room: names only, numbered copies folded ("lamp x3" is lamp, lamp 2 and lamp 3), grouped by room
    when objects say theirs, so the prompt grows by a few tokens a kind of object; the details are
    get_scene_info's."""
    if len(scene.objects) <= COMPACT_ABOVE:
        return "; ".join(o.name + (f" ({', '.join(o.uses[:3])})" if o.uses else "") for o in scene.objects)
    rooms: dict[str | None, list[str]] = {}
    for o in scene.objects:
        rooms.setdefault(getattr(o, "room", None), []).append(o.name)
    listed = {room: fold_copies(names) for room, names in rooms.items()}
    parts = [(f"{room}: " if room else "") + ", ".join(names) for room, names in listed.items()]
    # the note explains the folding with the room's own first folded name, not a fixed example
    folded = next((_FOLDED.match(n) for room, names in rooms.items() for n in listed[room] if n not in names), None)
    note = ""
    if folded is not None:
        base, k = folded.group(1), int(folded.group(2))
        copies = [base] + [f"{base} {i}" for i in range(2, k + 1)]
        note = f'"{base} x{k}" means {", ".join(copies[:-1])} and {copies[-1]}; '
    return "; ".join(parts) + " (" + note + "get_scene_info gives each object's details)"


_COPY = re.compile(r"^(.*\S) (\d+)$")
_FOLDED = re.compile(r"^(.*\S) x(\d+)$")


def fold_copies(names: list[str]) -> list[str]:
    """Names in order, numbered copies 2.. of a name folded into it: ["lamp", "sofa", "lamp 2",
    "lamp 3"] -> ["lamp x3", "sofa"]. Copies that are not exactly 2..n stay as they are."""
    present = set(names)
    copies: dict[str, list[int]] = {}
    for name in names:
        m = _COPY.match(name)
        if m and m.group(1) in present:
            copies.setdefault(m.group(1), []).append(int(m.group(2)))
    folded = {base for base, nums in copies.items() if sorted(nums) == list(range(2, len(nums) + 2))}
    out = []
    for name in names:
        m = _COPY.match(name)
        if m and m.group(1) in folded:
            continue
        out.append(f"{name} x{len(copies[name]) + 1}" if name in folded else name)
    return out
