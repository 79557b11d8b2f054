"""Sharded generation and its merge (lgdkit.shard, lgdkit.data.shards): the union of the N shards is the
unsharded dataset, byte for byte; the merge refuses anything else in one sentence and leaves nothing behind."""

import json
import shutil
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from lgdkit.data.native import MANIFEST_FILE, SCENES_FILE
from lgdkit.data.shards import merge_shards
from lgdkit.data.synthetic import generate_dataset
from lgdkit.errors import DataFormatError, InputError
from lgdkit.shard import batch_in_shard, format_indices, parse_shard, scene_in_shard

SEED, SCENES, SIZE = 5, 7, 64


def _files(root: Path) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _rows(root: Path, name: str) -> list:
    return sorted((root / name).read_text().splitlines())


@pytest.fixture(scope="module")
def gen(tmp_path_factory):
    root = tmp_path_factory.mktemp("shards")
    generate_dataset(root / "whole", SCENES, seed=SEED, size=SIZE, progress=False)
    for k in range(3):
        generate_dataset(root / f"s{k}", SCENES, seed=SEED, size=SIZE, progress=False, shard=f"{k}/3")
    return root


@given(st.integers(1, 9).flatmap(lambda n: st.tuples(st.just(n), st.integers(1, 40), st.integers(1, 7))))
def test_the_shards_of_a_range_partition_it(case):
    n, total, batch = case
    for rule in (lambda i, s: scene_in_shard(i, s), lambda i, s: batch_in_shard(i, batch, s)):
        owners = [[k for k in range(n) if rule(i, (k, n))] for i in range(total)]
        assert all(len(o) == 1 for o in owners)


def test_parse_shard_refuses_what_is_not_k_of_n():
    assert parse_shard("2/4") == (2, 4) and parse_shard((0, 1)) == (0, 1)
    for bad in ("4/4", "-1/4", "1/0", "1", "a/b", "1/2/3"):
        with pytest.raises(InputError, match="K/N"):
            parse_shard(bad)
    assert format_indices([9, 1, 2, 3, 7]) == "1-3, 7, 9"


def test_each_shard_holds_its_scene_indices_with_global_ids(gen):
    for k in range(3):
        ids = [json.loads(line)["scene_id"] for line in (gen / f"s{k}" / SCENES_FILE).read_text().splitlines()]
        assert ids == [f"{i:07d}" for i in range(SCENES) if i % 3 == k]
        info = json.loads((gen / f"s{k}" / "info.json").read_text())
        assert info["shard"] == {"index": k, "count": 3}
    assert "shard" not in json.loads((gen / "whole" / "info.json").read_text())


def test_union_of_the_shards_is_the_unsharded_dataset_byte_for_byte(gen, tmp_path):
    summary = merge_shards(tmp_path / "merged", [gen / "s2", gen / "s0", gen / "s1"])
    assert summary["scenes"] == SCENES and summary["shards"] == 3
    whole, merged = _files(gen / "whole"), _files(tmp_path / "merged")
    assert sorted(whole) == sorted(merged) and len([f for f in whole if f.startswith("images/")]) == SCENES
    for name in whole:
        assert merged[name] == whole[name], name  # images, depth, seg, both index files and info.json
    for name in (SCENES_FILE, MANIFEST_FILE):
        assert _rows(gen / "whole", name) == _rows(tmp_path / "merged", name)
    assert not [p for p in tmp_path.iterdir() if p.name != "merged"]  # no temporary folder left


def test_a_shard_resumes_and_refuses_another_shard_or_none(gen, tmp_path):
    out = tmp_path / "s1"
    generate_dataset(out, 4, seed=SEED, size=SIZE, progress=False, shard="1/3")  # scene 1 only
    s = generate_dataset(out, SCENES, seed=SEED, size=SIZE, progress=False, shard="1/3")
    assert s["scenes_written"] == 1 and s["scenes_total"] == 2  # scene 4 added, scene 1 kept
    assert _files(out) == _files(gen / "s1")
    for other, said in (("2/3", "holds shard 1/3, not shard 2/3"), (None, "not an unsharded dataset")):
        with pytest.raises(DataFormatError, match=said):
            generate_dataset(out, SCENES, seed=SEED, size=SIZE, progress=False, shard=other)
    with pytest.raises(DataFormatError, match="holds an unsharded dataset, not shard 0/3"):
        generate_dataset(gen / "whole", SCENES, seed=SEED, size=SIZE, progress=False, shard="0/3")


def _refusal(out, dirs) -> str:
    with pytest.raises((DataFormatError, InputError)) as err:
        merge_shards(out, dirs)
    assert not Path(out).exists() and not list(Path(out).parent.glob(".*merge*"))
    msg = str(err.value)
    assert "\n" not in msg
    return msg


def test_merge_refuses_a_missing_shard(gen, tmp_path):
    msg = _refusal(tmp_path / "m", [gen / "s0", gen / "s2"])
    assert msg == "Shard 1/3 missing: give all 3 shard folders (got 0/3, 2/3)."


def test_merge_refuses_mismatched_settings(gen, tmp_path):
    generate_dataset(tmp_path / "other", SCENES, seed=SEED + 1, size=SIZE, progress=False, shard="1/3")
    msg = _refusal(tmp_path / "m", [gen / "s0", tmp_path / "other", gen / "s2"])
    assert "another 'seed'" in msg and "(6 vs 5)" in msg
    generate_dataset(tmp_path / "split2", SCENES, seed=SEED, size=SIZE, progress=False, shard="1/2")
    assert "shards of different splits" in _refusal(tmp_path / "m", [gen / "s0", tmp_path / "split2"])
    assert "is not a shard" in _refusal(tmp_path / "m", [gen / "whole"])


def test_merge_refuses_duplicate_scenes(gen, tmp_path):
    assert "Shard 1/3 is given twice" in _refusal(tmp_path / "m", [gen / "s0", gen / "s1", gen / "s1", gen / "s2"])
    # a scene of shard 1 copied into shard 2's folder (its line and files): in both, and misplaced
    bad = tmp_path / "s2"
    shutil.copytree(gen / "s2", bad)
    line = (gen / "s1" / SCENES_FILE).read_text().splitlines()[0]
    rec = json.loads(line)
    for key in ("image", "depth", "seg"):
        shutil.copyfile(gen / "s1" / rec[key], bad / rec[key])
    with open(bad / SCENES_FILE, "a") as f:
        f.write(line + "\n")
    assert "Scene 0000001 is in both" in _refusal(tmp_path / "m", [gen / "s0", gen / "s1", bad])


def test_merge_names_the_absent_scene_indices_and_their_shard(gen, tmp_path):
    short = tmp_path / "s1"
    generate_dataset(short, 2, seed=SEED, size=SIZE, progress=False, shard="1/3")  # a run stopped after scene 1
    # scenes_requested says 7: scene 4 is absent
    info = json.loads((short / "info.json").read_text())
    info["scenes_requested"] = SCENES
    (short / "info.json").write_text(json.dumps(info))
    msg = _refusal(tmp_path / "m", [gen / "s0", short, gen / "s2"])
    assert msg == ("Scene indices 4 are absent (of 0-6); resume shard 1/3 with the same command to finish "
                   "them.")


def test_merge_refuses_an_existing_output_and_a_missing_folder(gen, tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("keep")
    with pytest.raises(InputError, match="exists and is not empty"):
        merge_shards(tmp_path / "full", [gen / "s0", gen / "s1", gen / "s2"])
    assert (tmp_path / "full" / "x").read_text() == "keep"
    with pytest.raises(InputError, match="does not exist"):
        merge_shards(tmp_path / "m", [gen / "s0", tmp_path / "nowhere"])


def test_cli_generate_shard_and_merge(gen, tmp_path, capsys):
    from lgdkit.cli import main

    for k in range(2):
        assert main(["data", "generate", str(tmp_path / f"c{k}"), "--scenes", "3", "--seed", str(SEED), "--size",
                     str(SIZE), "--shard", f"{k}/2", "--quiet"]) == 0
    assert main(["data", "merge", str(tmp_path / "m"), str(tmp_path / "c0"), str(tmp_path / "c1")]) == 0
    whole = _files(gen / "whole")
    merged = _files(tmp_path / "m")
    assert all(merged[f] == whole[f] for f in merged if f.startswith(("images/", "depth/", "seg/")))
    capsys.readouterr()
    assert main(["data", "merge", str(tmp_path / "m2"), str(tmp_path / "c0")]) == 2
    assert capsys.readouterr().err.strip().endswith("Shard 1/2 missing: give all 2 shard folders (got 0/2).")
    assert main(["data", "generate", str(tmp_path / "x"), "--scenes", "3", "--shard", "2/2"]) == 2


def test_merge_refuses_a_shard_that_a_generator_is_writing(gen, tmp_path):
    from lgdkit.data.native import lock_for_writing

    lock = lock_for_writing(gen / "s1")
    try:
        assert "is being written by another lgdkit process" in _refusal(tmp_path / "m", [gen / "s0", gen / "s1",
                                                                                          gen / "s2"])
    finally:
        lock.close()
