"""Prompt templates and unambiguous referring expressions (lgdkit.scene.prompts)."""

import numpy as np

from lgdkit.scene import CATEGORIES, HELDOUT_TEMPLATES, TEMPLATES, SceneSpec, make_prompt, sample_scene_spec
from lgdkit.scene.builder import ObjectSpec, assign_size_words
from lgdkit.scene.colors import COLOR_NAMES
from lgdkit.scene.prompts import referring_expression, resolve_reference


def test_thirty_training_templates_and_a_disjoint_heldout_set():
    assert len(TEMPLATES) >= 30 and len(HELDOUT_TEMPLATES) >= 6
    assert not set(TEMPLATES) & set(HELDOUT_TEMPLATES)
    assert not set(TEMPLATES.values()) & set(HELDOUT_TEMPLATES.values())
    for tid, text in {**TEMPLATES, **HELDOUT_TEMPLATES}.items():
        assert "{obj}" in text
        assert ("{part}" in text) == ("part" in tid)
        assert not set(text.split()) & set(COLOR_NAMES)  # templates never carry a colour word


def test_every_prompt_names_exactly_one_object_of_its_scene():
    rng = np.random.default_rng(1)
    made = unreferable = 0
    for _ in range(150):
        spec = sample_scene_spec(rng, (2, 8))
        for o in spec.objects:
            cat = CATEGORIES[o.category]
            part = cat.parts[int(rng.integers(len(cat.parts)))] if rng.random() < 0.5 else None
            out = make_prompt(rng, spec, o.id, part, "heldout" if rng.random() < 0.2 else "train")
            if out is None:
                unreferable += 1
                same = [q for q in spec.objects if q.category == o.category and q.color == o.color]
                assert len(same) > 1  # only look-alikes make an object unnameable
                continue
            text, tid = out
            assert tid in TEMPLATES or tid in HELDOUT_TEMPLATES
            assert resolve_reference(text, spec, o.category) == [o.id], (text, spec.objects)
            if part:
                assert part in text
            made += 1
    assert made > 300 and unreferable < made * 0.1


def test_size_words_disambiguate_same_colour_instances_and_identical_twins_are_refused():
    def obj(i, scale, color="red"):
        return ObjectSpec(id=i, category="mug", color=color, scale=scale, shape_seed=i, xy_m=(0, 0), yaw_rad=0)

    objs = [obj(0, 0.8), obj(1, 1.1)]
    assign_size_words(objs)
    spec = SceneSpec(style="plain", objects=objs)
    rng = np.random.default_rng(0)
    assert referring_expression(rng, spec, 0) == "small red mug" or referring_expression(rng, spec, 0) == "small mug"
    assert resolve_reference(make_prompt(rng, spec, 1, None)[0], spec, "mug") == [1]
    twins = [obj(0, 1.0), obj(1, 1.05)]
    assign_size_words(twins)
    assert make_prompt(rng, SceneSpec(style="plain", objects=twins), 0, None) is None
    spec = SceneSpec(style="plain", objects=[obj(0, 1.0), obj(1, 1.0, "blue")])
    assert referring_expression(rng, spec, 1).endswith("blue mug")
