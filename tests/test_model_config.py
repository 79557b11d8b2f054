"""LGDConfig: every field's type and range is checked in one place, whatever builds the config (issue 16)."""

import dataclasses
import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from lgdkit.errors import InputError, ModelFileError
from lgdkit.model.config import _HINTS, CHOICES, LIMITS, LGDConfig, Range, make_config

FIELDS = {f.name: f for f in dataclasses.fields(LGDConfig)}


def in_range(r: Range, integer: bool):
    if integer:
        lo, hi = int(r.lo) + (1 if r.lo_open else 0), int(r.hi)
        return st.integers(lo // r.step + (lo % r.step > 0), hi // r.step).map(lambda k: k * r.step)
    return st.floats(r.lo, r.hi, exclude_min=r.lo_open, allow_nan=False)


@st.composite
def valid_configs(draw) -> dict:
    d = {}
    for name, r in LIMITS.items():
        d[name] = draw(in_range(r, _HINTS[name] is int))
    for name, options in CHOICES.items():
        d[name] = draw(st.sampled_from(options))
    d["n_heads"] = draw(st.sampled_from([h for h in (1, 2, 4, 8) if d["d_model"] % h == 0]))
    d["steps"] = draw(st.integers(1, d["T"]))
    for name in ("vision_pretrained", "vision_multi_scale", "vision_fine", "use_x0_tilde", "denoiser_local",
                 "score_head"):
        d[name] = draw(st.booleans())
    d["vision_weights"] = draw(st.none() | st.text(max_size=8))
    d["notes"] = draw(st.dictionaries(st.text(max_size=3), st.integers(), max_size=2))
    return d


@settings(max_examples=300, deadline=None)
@given(valid_configs())
def test_every_valid_config_loads_and_round_trips(d):
    cfg = LGDConfig.from_dict(d)
    again = LGDConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg
    assert all(isinstance(getattr(cfg, n), float) for n, h in _HINTS.items() if h is float)


def wrong_values(name: str):
    """Values of the wrong type or out of range for field ``name``."""
    hint = _HINTS[name]
    wrong_type = [None, [1], {"a": 1}] if hint is not dict else ["x", 1, None]
    if hint is int:
        wrong_type += ["abc", "224", 128.5, True, float("nan"), 1e9 + 0.5]
    elif hint is float:
        wrong_type += ["0.1", True, float("nan"), float("inf"), -float("inf")]
    elif hint is bool:
        wrong_type += [0, 1, "true"]
    elif hint is str:
        wrong_type += [3, 1.5]
    elif hint == (str | None):
        wrong_type = [3, [], True]
    if name in LIMITS:
        r = LIMITS[name]
        wrong_type += [r.lo - 1, r.hi + 1, r.hi * 1000] if hint is int else [r.lo - 0.5, r.hi * 2 + 1]
        if r.lo_open:
            wrong_type.append(r.lo)
        if r.step > 1:
            wrong_type.append(int(r.lo) + r.step // 2)
    if name in CHOICES:
        wrong_type += ["euler", CHOICES[name][0].upper() + "x"]
    return st.sampled_from(wrong_type)


bad_fields = st.sampled_from(sorted(n for n in FIELDS if n != "preset"))


@settings(max_examples=400, deadline=None)
@given(valid_configs(), bad_fields.flatmap(lambda n: st.tuples(st.just(n), wrong_values(n))))
def test_a_wrong_value_in_any_field_is_one_line_naming_it(d, bad):
    name, value = bad
    d[name] = value
    with pytest.raises(ModelFileError) as info:
        LGDConfig.from_dict(d, where="m/config.json")
    msg = str(info.value)
    assert f"'{name}'" in msg and msg.startswith("m/config.json: ") and "\n" not in msg
    if value is not None:  # (an override of None means "not given")
        with pytest.raises(InputError, match=f"'{name}'"):  # --set FIELD=VALUE goes through the same check
            make_config("tiny", **{name: value})


@pytest.mark.parametrize("overrides, message", [
    ({"n_heads": 3, "d_model": 64}, "'n_heads' .* must divide 'd_model'"),
    ({"T": 50, "steps": 60}, "'steps' .* at most 'T'"),
])
def test_fields_that_must_fit_each_other(overrides, message):
    with pytest.raises(InputError, match=message):
        make_config("tiny", **overrides)


# ------------------------------------------------------------------------------ the probes, on disk
def _edit_config(src, dst, **changes):
    import shutil

    shutil.copytree(src, dst)
    meta = json.loads((dst / "config.json").read_text())
    for k, v in changes.items():
        if k == "format_version":
            meta[k] = v
        else:
            meta["config"][k] = v
    (dst / "config.json").write_text(json.dumps(meta))
    return dst


@pytest.mark.parametrize("change", [
    {"d_model": "abc"}, {"d_model": 128.5}, {"d_model": -1}, {"d_model": 1e9}, {"n_heads": 3}, {"T": 0},
    {"samples": 0}, {"samples": 1e8}, {"samples": 100_000_000}, {"image_size": "224"},
    {"format_version": float("nan")}, {"format_version": "1"}, {"dropout": -0.1}, {"sampler": "euler"},
])
def test_bad_config_json_is_one_line_before_a_model_is_built(tiny_ckpt, tmp_path, change):
    from lgdkit.model.io import load_model

    d = _edit_config(tiny_ckpt, tmp_path / "m", **change)
    with pytest.raises(ModelFileError) as info:
        load_model(d)
    assert str(list(change)[0]) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("kind", ["nan", "int8", "inf"])
def test_nan_or_integer_weights_are_refused(tiny_ckpt, tmp_path, kind):
    import shutil

    from safetensors.torch import load_file, save_file

    from lgdkit.model.io import load_model

    d = tmp_path / "m"
    shutil.copytree(tiny_ckpt, d)
    tensors = load_file(str(d / "model.safetensors"))
    name = next(k for k, v in tensors.items() if v.is_floating_point() and v.numel() > 4)
    if kind == "int8":
        tensors[name] = tensors[name].to(torch.int8)
    else:
        tensors[name] = tensors[name].clone()
        tensors[name].view(-1)[3] = math.nan if kind == "nan" else math.inf
    save_file(tensors, str(d / "model.safetensors"))
    with pytest.raises(ModelFileError, match=f"tensor {name} (is int8|holds NaN)"):
        load_model(d)


@pytest.mark.parametrize("kw, message", [
    ({"steps": 0}, "steps must be >= 1"), ({"steps": -5}, "steps must be >= 1"),
    ({"samples": 0}, "samples must be >= 1"), ({"samples": 10**8}, "samples must be .* <= 1024"),
    ({"sampler": "euler"}, "sampler must be one of ddim, ddpm"), ({"steps": 2000}, "at most the model's T"),
    ({"steps": 2.5}, "steps must be an integer"),
])
def test_bad_sampling_arguments_are_one_line(tiny_ckpt, kw, message):
    from lgdkit.model.io import load_model

    model = load_model(tiny_ckpt)
    img = np.zeros((40, 50, 3), np.uint8)
    with pytest.raises(InputError, match=message):
        model.predict(img, "grasp the mug", **kw)


def test_model_outputs_are_checked_for_shape_and_finiteness():
    from lgdkit.model.lgd import check_outputs

    g, a = check_outputs(torch.zeros(4, 6), torch.zeros(5, 7), 4, (5, 7), "m")
    assert g.dtype == np.float32 and a.shape == (5, 7)
    for grasps, attn, message in ((torch.zeros(3, 6), torch.zeros(5, 7), r"grasps of shape \[3, 6\]"),
                                  (torch.zeros(4, 5), torch.zeros(5, 7), r"expected \[4, 6\]"),
                                  (torch.zeros(4, 6), torch.zeros(7, 5), "attention map of shape"),
                                  (torch.full((4, 6), math.nan), torch.zeros(5, 7), "NaN or infinite"),
                                  (torch.zeros(4, 6), torch.full((5, 7), math.inf), "NaN or infinite")):
        with pytest.raises(ModelFileError, match=message):
            check_outputs(grasps, attn, 4, (5, 7), "m")


def test_the_shipped_presets_and_the_default_model_are_valid():
    from lgdkit.model.config import PRESETS
    from lgdkit.model.io import DEFAULT_MODEL, read_config

    for preset in PRESETS:
        make_config(preset)
    if (DEFAULT_MODEL / "config.json").exists():
        read_config(DEFAULT_MODEL)
