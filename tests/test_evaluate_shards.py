"""Sharded evaluation (``lgdkit eval --shard K/N`` then ``--merge``): the merged figures are one run's."""

import json

import pytest
from blocks_dataset import make_blocks_dataset

from lgdkit.errors import InputError
from lgdkit.evaluate import evaluate, merge_shards
from lgdkit.model.config import make_config
from lgdkit.model.lgd import LGD

BATCH = 4  # 14 samples: batches 0-2 full, batch 3 of two


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    import torch

    torch.manual_seed(0)
    data = make_blocks_dataset(tmp_path_factory.mktemp("blocks") / "data", scenes=7)
    return LGD(make_config("tiny")), data


def _figures(res: dict) -> dict:
    return {k: v for k, v in res.items() if k != "ms_per_query"}


def _on_own_machine(tmp_path, monkeypatch, name):
    """Each shard computes its own feature and prompt caches, as on a machine of its own."""
    from lgdkit.cache import ENV

    monkeypatch.setenv(ENV, str(tmp_path / name))


@pytest.mark.parametrize("n", [2, 3])
def test_merged_shards_give_the_figures_and_grasps_of_one_run(setup, n, tmp_path, monkeypatch):
    model, data = setup
    _on_own_machine(tmp_path, monkeypatch, "whole")
    whole = evaluate(model, data, samples=4, batch_size=BATCH, show_progress=False)
    records = []
    for k in range(n):
        _on_own_machine(tmp_path, monkeypatch, f"shard{k}")
        records.append(evaluate(model, data, samples=4, batch_size=BATCH, show_progress=False, shard=f"{k}/{n}"))
    assert all((tmp_path / f"shard{k}").is_dir() for k in range(n))
    assert sorted(o["index"] for r in records for o in r["outcomes"]) == list(range(14))
    assert all(len(r["outcomes"]) < 14 for r in records)
    merged = merge_shards(records[::-1])
    assert _figures(merged) == _figures(whole)
    assert whole["n_seen"] + whole["n_unseen"] == 14 and whole["n_seen"] and whole["n_unseen"]
    # beyond the coarse figures: every sample's top-1 grasp is the one the whole run samples
    one = evaluate(model, data, samples=4, batch_size=BATCH, show_progress=False, shard="0/1")["outcomes"]
    by_index = {o["index"]: o for r in records for o in r["outcomes"]}
    assert [by_index[o["index"]] for o in one] == one


def test_cli_shards_then_merge(setup, tmp_path, capsys, monkeypatch):
    from lgdkit.cli import main
    from lgdkit.model.io import write_model_dir

    model, data = setup
    ckpt = tmp_path / "m"
    write_model_dir(model, ckpt)
    common = ["eval", "--model", str(ckpt), "--data", data, "--samples", "4", "--batch-size", str(BATCH),
              "--quiet"]
    files = []
    for k in range(2):
        capsys.readouterr()
        assert main(common + ["--shard", f"{k}/2"]) == 0
        files.append(tmp_path / f"e{k}.json")
        files[-1].write_text(capsys.readouterr().out)
    assert main(common + ["--json"]) == 0
    whole = json.loads(capsys.readouterr().out)
    assert main(["eval", "--merge", *map(str, files), "--json"]) == 0
    assert _figures(json.loads(capsys.readouterr().out)) == _figures(whole)
    assert main(["eval", "--merge", str(files[0])]) == 2
    assert capsys.readouterr().err.strip().endswith("Shard 1/2 missing: give all 2 shard files.")


def test_merge_refuses_missing_duplicate_and_mismatched_shards(setup):
    model, data = setup
    recs = [evaluate(model, data, samples=2, batch_size=BATCH, show_progress=False, shard=f"{k}/3") for k in range(3)]
    with pytest.raises(InputError, match=r"^Shards 1/3, 2/3 missing: give all 3 shard files\.$"):
        merge_shards(recs[:1])
    with pytest.raises(InputError, match=r"Shard 2/3 is given twice"):
        merge_shards(recs + recs[2:])
    other = evaluate(model, data, samples=2, batch_size=BATCH, show_progress=False, shard="1/3", seed=1)
    with pytest.raises(InputError, match=r"another 'seed'.*\(1 vs 0\)"):
        merge_shards([recs[0], other, recs[2]])
    judged = evaluate(model, data, samples=2, batch_size=BATCH, show_progress=False, shard="1/3", jaws="half-opening")
    with pytest.raises(InputError, match=r"another 'jaws'.*\('half-opening' vs None\)"):
        merge_shards([recs[0], judged, recs[2]])
    cut = json.loads(json.dumps(recs[1]))
    cut["outcomes"] = cut["outcomes"][1:]
    with pytest.raises(InputError, match=r"^Samples 4 have no outcome \(of 14\)\.$"):
        merge_shards([recs[0], cut, recs[2]])
    with pytest.raises(InputError, match="--out draws the pictures of a whole run"):
        evaluate(model, data, shard="0/2", out="figs", show_progress=False)
