"""Grasp instructions: templates, unambiguous referring expressions, and a checker for them.

A referring expression is ``[size] [colour] noun``: the colour or size word is added when another object of
the same category is in the scene (whichever tells them apart), and the colour sometimes at random.
Object-level templates target the category's grasp part (the part people hold: a mug's handle); part-level
templates name a part. ``HELDOUT_TEMPLATES`` are never used for training data by default: they measure
language generalisation (their ids are listed under ``heldout_templates`` in a dataset's info.json).
"""

from __future__ import annotations

import re
from typing import Sequence

import numpy as np

from lgdkit.scene.assets import spec_categories
from lgdkit.scene.builder import SceneSpec
from lgdkit.scene.colors import COLOR_NAMES

SIZE_WORDS = ("small", "large")

OBJECT_TEMPLATES = (
    "pick up the {obj}", "grasp the {obj}", "give me the {obj}", "hand me the {obj}", "grab the {obj}",
    "can you pass me the {obj}", "please pick up the {obj}", "i need the {obj}", "fetch the {obj}",
    "lift the {obj}", "take the {obj}", "bring me the {obj}", "get the {obj} for me", "pass the {obj}",
    "hold the {obj}", "pick the {obj} up", "could you grab the {obj}", "i want the {obj}",
    "grasp the {obj} on the table", "pick up the {obj} from the table",
)
PART_TEMPLATES = (
    "grasp the {obj} by its {part}", "pick up the {obj} by the {part}", "hold the {part} of the {obj}",
    "grab the {obj} by its {part}", "take the {obj} by the {part}", "lift the {obj} holding its {part}",
    "give me the {obj}, holding it by the {part}", "grip the {part} of the {obj}",
    "hand me the {obj} by its {part}", "pick up the {part} of the {obj}", "grasp the {part} on the {obj}",
    "seize the {obj} by its {part}",
)
HELDOUT_OBJECT_TEMPLATES = (
    "could you get me the {obj}", "i would like the {obj}", "move the {obj} for me", "secure the {obj}",
)
HELDOUT_PART_TEMPLATES = (
    "catch hold of the {obj} by its {part}", "clutch the {part} of the {obj}",
    "the {obj}: take it by the {part}", "use the {part} to lift the {obj}",
)

TEMPLATES: dict[str, str] = {
    **{f"obj{i:02d}": t for i, t in enumerate(OBJECT_TEMPLATES)},
    **{f"part{i:02d}": t for i, t in enumerate(PART_TEMPLATES)},
}
HELDOUT_TEMPLATES: dict[str, str] = {
    **{f"hobj{i:02d}": t for i, t in enumerate(HELDOUT_OBJECT_TEMPLATES)},
    **{f"hpart{i:02d}": t for i, t in enumerate(HELDOUT_PART_TEMPLATES)},
}
ALL_TEMPLATES = {**TEMPLATES, **HELDOUT_TEMPLATES}
# Probability of naming the colour although the category alone is unambiguous.
EXTRA_COLOR_PROB = 0.3


def part_word(part: str) -> str:
    return part.replace("_", " ")


def _matches(obj, color: str | None, size: str | None) -> bool:
    return (color is None or obj.color == color) and (size is None or obj.size_word == size)


def referring_expression(rng: np.random.Generator, spec: SceneSpec, target_object_id: int) -> str | None:
    """``[size] [colour] noun`` naming exactly one object of ``spec``, or None when none can."""
    target = spec.object(target_object_id)
    noun = spec_categories(spec)[target.category].noun
    same = [o for o in spec.objects if o.category == target.category]
    if len(same) == 1:
        return f"{target.color} {noun}" if rng.random() < EXTRA_COLOR_PROB else noun
    options = [(target.color, None), (None, target.size_word), (target.color, target.size_word)]
    if rng.random() < 0.5:
        options[0], options[1] = options[1], options[0]
    for color, size in options:
        if size is None and color is None:
            continue
        if target.size_word is None and size is not None:
            continue
        if sum(_matches(o, color, size) for o in same) == 1:
            return " ".join(w for w in (size, color, noun) if w)
    return None


def make_prompt(rng: np.random.Generator, spec: SceneSpec, target_object_id: int, part: str | None,
                templates: str = "train") -> tuple[str, str] | None:
    """An instruction for ``target_object_id`` (``part`` None = object level); returns (text, template_id).

    templates: ``train`` (TEMPLATES) or ``heldout`` (HELDOUT_TEMPLATES). None when the object cannot be
    named unambiguously in this scene.
    """
    ref = referring_expression(rng, spec, target_object_id)
    if ref is None:
        return None
    table = TEMPLATES if templates == "train" else HELDOUT_TEMPLATES
    kind = "part" if part is not None else "obj"
    ids = [k for k in table if k.lstrip("h").startswith(kind)]
    tid = ids[int(rng.integers(len(ids)))]
    text = table[tid].format(obj=ref, part=part_word(part) if part else "")
    return text, tid


def resolve_reference(text: str, spec: SceneSpec, category: str) -> list[int]:
    """Ids of the objects of ``category`` in ``spec`` that ``text`` could mean (its colour and size words).

    An independent check of ``make_prompt``: a good prompt resolves to exactly one id.
    """
    words = set(re.findall(r"[a-z]+", text.lower()))
    if not set(spec_categories(spec)[category].noun.split()) <= words:
        return []
    colors = [c for c in COLOR_NAMES if c in words]
    sizes = [s for s in SIZE_WORDS if s in words]
    if len(colors) > 1 or len(sizes) > 1:
        return []
    color, size = (colors or [None])[0], (sizes or [None])[0]
    return [o.id for o in spec.objects if o.category == category and _matches(o, color, size)]


def template_ids(kind: str = "train") -> Sequence[str]:
    return tuple(TEMPLATES if kind == "train" else HELDOUT_TEMPLATES)
