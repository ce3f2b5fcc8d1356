"""The bake report: what a bake approximated or left out, grouped by what it is about (no bpy).

Every export and solver warning names what it is about in quotes, mostly with its kind before
it (``object 'X'``, ``material 'M'``, ``sun 'S'``, ``world 'W'``); the report groups the lines
under the first name, in the order they first appear, so the panel can show them per object
(and per material, light, world).  Lines that name nothing go under "Scene".
"""

from __future__ import annotations

import json
import re

__all__ = ["group", "to_json", "from_json", "solver_notes"]

#: The first quoted name of a line, and the word before it when that says what it is.
_SUBJECT = re.compile(r"(?:\b([a-z]+(?: light)?)s? )?'([^']*)'")
_KINDS = {
    "object", "material", "light", "area light", "point light", "spot light", "sun light", "sun",
    "spot", "world", "collection", "text", "curve", "surface", "metaball", "instance",
}


def group(warnings: list[str]) -> list[tuple[str, list[str]]]:
    """``[(subject, lines)]``: the warnings under the first thing each one names."""
    order: list[str] = []
    lines: dict[str, list[str]] = {}
    for w in warnings:
        m = _SUBJECT.search(w)
        if m is None:
            subject = "Scene"
        elif m.group(1) in _KINDS:
            subject = f"{m.group(1).capitalize()} '{m.group(2)}'"
        else:
            subject = f"'{m.group(2)}'"
        if subject not in lines:
            order.append(subject)
            lines[subject] = []
        if w not in lines[subject]:
            lines[subject].append(w)
    return [(s, lines[s]) for s in order]


def to_json(warnings: list[str]) -> str:
    """The report as stored with the bake (a JSON list of [subject, lines])."""
    return json.dumps(group(warnings))


def from_json(text: str) -> list[tuple[str, list[str]]]:
    """The stored report; an empty or unreadable one is empty."""
    try:
        data = json.loads(text) if text else []
        return [(str(s), [str(x) for x in ls]) for s, ls in data]
    except (ValueError, TypeError):
        return []


def solver_notes(stats: dict) -> list[str]:
    """Report lines for what the solve decided about the scene (its ``stats``): the two-sided
    objects whose bake shows the back of their faces, because their front gets almost none of
    their light."""
    return [
        f"object '{name}' is lit only on the back of its faces (normals pointing away from the light?): "
        "the bake shows that side"
        for name in stats.get("back_shown", [])
    ]
