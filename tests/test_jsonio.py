"""Bounded JSON reading: one reader for every JSON file, bounded in depth, size and time (issue 16)."""

import json
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lgdkit import jsonio
from lgdkit.errors import CalibrationError, DataFormatError, InputError, LgdkitError, ModelFileError

DEEP = "[" * 100_000 + "]" * 100_000

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=4),
    max_leaves=30)


def depth_of(v) -> int:
    if isinstance(v, list):
        return 1 + max((depth_of(x) for x in v), default=0)
    if isinstance(v, dict):
        return 1 + max((depth_of(x) for x in v.values()), default=0)
    return 0


@settings(max_examples=300, deadline=None)
@given(st.lists(json_values, min_size=1, max_size=5), st.booleans())
def test_max_depth_is_the_nesting_of_each_line(values, ascii_only):
    lines = [json.dumps(v, ensure_ascii=ascii_only) for v in values]
    depth, line = jsonio.max_depth("\n".join(lines).encode())
    want = [depth_of(v) for v in values]
    assert depth == max(want)
    if depth:
        assert line == want.index(depth) + 1
    for text in lines:  # loads agrees with json.loads below the cap
        assert jsonio.loads(text, "x") == json.loads(text)


@settings(max_examples=100, deadline=None)
@given(st.integers(jsonio.MAX_JSON_DEPTH + 1, 5000), st.sampled_from(["[", '{"a":']))
def test_too_deep_is_one_line_at_any_depth(depth, opener):
    closer = "]" if opener == "[" else "}"
    with pytest.raises(DataFormatError, match=f"nests {depth} levels"):
        jsonio.loads(opener * depth + "1" + closer * depth, "x")
    # brackets inside strings are not nesting
    assert jsonio.loads(json.dumps({"prompt": opener * depth}), "x") == {"prompt": opener * depth}


def test_deep_json_is_refused_in_linear_time():
    t0 = time.perf_counter()
    with pytest.raises(DataFormatError, match="nests 100000 levels"):
        jsonio.loads(DEEP, "x")
    assert time.perf_counter() - t0 < 1.0


def test_size_caps_and_non_regular_files(tmp_path, monkeypatch):
    import os

    monkeypatch.setattr(jsonio, "MAX_JSON_BYTES", 100)
    (tmp_path / "big.json").write_text(json.dumps(["x" * 200]))
    with pytest.raises(InputError, match="at most 100"):
        jsonio.read_json(tmp_path / "big.json", "f", InputError)
    os.mkfifo(tmp_path / "fifo.json")
    with pytest.raises(InputError, match="not a regular file"):
        jsonio.read_json(tmp_path / "fifo.json", "f", InputError)


# ------------------------------------------------------------------------------------- the five entry points
def _native(tmp_path):
    from test_data_native import write

    root = tmp_path / "ds"
    write(root, 1)
    return root


def entry_manifest(tmp_path):
    from lgdkit.data.native import MANIFEST_FILE, NativeDataset

    root = _native(tmp_path)
    with open(root / MANIFEST_FILE, "a") as f:
        f.write(DEEP + "\n")
    return lambda: NativeDataset(root), DataFormatError


def entry_info(tmp_path):
    from lgdkit.data.native import INFO_FILE, NativeDataset

    root = _native(tmp_path)
    (root / INFO_FILE).write_text(DEEP)
    return lambda: NativeDataset(root), DataFormatError


def entry_model_config(tmp_path):
    from lgdkit.model.io import read_config

    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "config.json").write_text(DEEP)
    return lambda: read_config(tmp_path / "m"), ModelFileError


def entry_calibration(tmp_path):
    from lgdkit.calibration.result import load_calibration

    (tmp_path / "calib.json").write_text('{"kind": ' + DEEP + "}")
    return lambda: load_calibration(tmp_path / "calib.json"), CalibrationError


def entry_batch(tmp_path):
    from lgdkit.detect import read_pairs

    (tmp_path / "q.jsonl").write_text('{"image": "a.png", "prompt": "grasp it", "x": ' + DEEP + "}\n")
    return lambda: read_pairs(tmp_path / "q.jsonl"), InputError


@pytest.mark.parametrize("entry", [entry_manifest, entry_info, entry_model_config, entry_calibration, entry_batch])
def test_json_nested_100000_deep_is_one_line_at_every_entry_point(entry, tmp_path):
    call, error = entry(tmp_path)
    t0 = time.perf_counter()
    with pytest.raises(error) as info:
        call()
    assert isinstance(info.value, LgdkitError) and "\n" not in str(info.value)
    assert "nests" in str(info.value)
    assert time.perf_counter() - t0 < 2.0


def test_a_deep_prompts_sidecar_is_one_line(tmp_path):
    from lgdkit.data.sidecar import PromptSidecar

    (tmp_path / "prompts.json").write_text('{"objects": ' + DEEP + "}")
    with pytest.raises(DataFormatError, match="nests 100001 levels"):
        PromptSidecar(tmp_path / "prompts.json", "test")
