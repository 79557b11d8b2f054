"""Feature caching: computed once per image, reused by subsets and by a grown dataset."""

import numpy as np
import pytest
import torch
from blocks_dataset import make_blocks_dataset

from lgdkit.data.formats import open_dataset
from lgdkit.data.split import Subset
from lgdkit.model.config import make_config
from lgdkit.model.lgd import LGD
from lgdkit.prepare import prepare


@pytest.fixture(scope="module")
def counted_model():
    torch.manual_seed(0)
    model = LGD(make_config("tiny")).eval()
    model.encoded = 0
    encode = model.core.encode_image

    def counting(images):
        model.encoded += images.shape[0]
        return encode(images)

    model.core.encode_image = counting
    return model


def _features(prep, i):
    return np.asarray(prep.features[prep.image_index[i]])


def test_subsets_and_a_grown_set_reuse_cached_features(tmp_path, counted_model):
    m = counted_model
    reader = open_dataset(make_blocks_dataset(tmp_path / "data", scenes=6))
    cache = tmp_path / "cache"
    n = len(reader)
    first = Subset(reader, range(n // 2))
    m.encoded = 0
    a = prepare(first, m, cache_dir=cache, show_progress=False)
    n_first = m.encoded
    assert n_first == len(set(str(reader[i].image) for i in range(n // 2)))
    assert len(list(cache.glob("*.paths.json"))) == 1

    m.encoded = 0
    full = prepare(reader, m, cache_dir=cache, show_progress=False)  # the "grown" set: only new images encoded
    n_images = len(set(str(reader[i].image) for i in range(n)))
    assert m.encoded == n_images - n_first
    assert len(list(cache.glob("*.paths.json"))) == 1 == len(list(cache.glob("features_*.letterbox.npy")))
    fresh = prepare(reader, m, cache_dir=tmp_path / "fresh", show_progress=False)
    for i in range(n):
        np.testing.assert_array_equal(_features(full, i), _features(fresh, i))
        np.testing.assert_allclose(full.letterbox[full.image_index[i]], fresh.letterbox[fresh.image_index[i]])
        np.testing.assert_array_equal(full.gt_all[i], fresh.gt_all[i])
    for i in range(n // 2):
        np.testing.assert_array_equal(_features(a, i), _features(full, i))

    m.encoded = 0
    files = sorted(cache.glob("*.npy"))
    part = Subset(reader, range(n // 3, n))  # inside the full cache: read its rows, write nothing
    p = prepare(part, m, cache_dir=cache, show_progress=False)
    assert m.encoded == 0 and sorted(cache.glob("*.npy")) == files
    for i in range(len(part)):
        np.testing.assert_array_equal(_features(p, i), _features(full, n // 3 + i))
        np.testing.assert_array_equal(p.gt_all[i], full.gt_all[n // 3 + i])
    b = p.batch(np.arange(len(part)))
    assert b["patches"].shape[0] == len(part)


def test_finer_features_get_their_own_cache_beside_the_plain_one(tmp_path):
    reader = open_dataset(make_blocks_dataset(tmp_path / "data", scenes=2))
    cache = tmp_path / "cache"
    kw = dict(vision="efficientnet_lite0", vision_pretrained=False)
    plain, fine = LGD(make_config("tiny", **kw)).eval(), LGD(make_config("tiny", vision_fine=True, **kw)).eval()
    a = prepare(reader, plain, cache_dir=cache, show_progress=False)
    b = prepare(reader, fine, cache_dir=cache, show_progress=False)
    assert _features(a, 0).shape[0] == 432 and _features(b, 0).shape[0] == 592
    assert len(list(cache.glob("features_*.paths.json"))) == 2  # neither replaces the other
    again = prepare(reader, plain, cache_dir=cache, show_progress=False)
    assert np.array_equal(_features(again, 0), _features(a, 0))


def test_caches_go_to_the_cache_folder_never_into_the_dataset(tmp_path, counted_model, monkeypatch):
    from lgdkit.cache import dataset_cache_dir

    data = make_blocks_dataset(tmp_path / "data", scenes=3)
    before = sorted(p.relative_to(data) for p in (tmp_path / "data").rglob("*"))
    monkeypatch.setenv("LGDKIT_CACHE", str(tmp_path / "mycache"))
    reader = open_dataset(data)
    m = counted_model
    m.encoded = 0
    prepare(reader, m, show_progress=False)
    assert m.encoded > 0
    assert sorted(p.relative_to(data) for p in (tmp_path / "data").rglob("*")) == before  # untouched
    where = dataset_cache_dir(data)
    assert where.parent.parent == tmp_path / "mycache" and where.name.startswith("data-")
    assert list(where.glob("features_*.npy")) and list(where.glob("prompts_*.pt"))
    m.encoded = 0
    prepare(open_dataset(data), m, show_progress=False)
    assert m.encoded == 0  # found again
    # another dataset of the same name elsewhere has its own folder
    assert dataset_cache_dir(tmp_path / "other" / "data") != where


def test_cache_root_defaults(monkeypatch, tmp_path):
    from pathlib import Path

    from lgdkit.cache import cache_root

    monkeypatch.delenv("LGDKIT_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_root() == tmp_path / "xdg" / "lgdkit"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache_root() == Path.home() / ".cache" / "lgdkit"


def test_partially_frozen_backbone_caches_its_frozen_prefix_and_trains_the_rest(tmp_path):
    """vision_freeze=partial (issue 15): prepare caches the frozen prefix's output (not the features, not the
    images), under a key of its own; a batch runs the trained suffix with gradients and gives the same
    features as the whole backbone on the image."""
    from lgdkit.model.config import LGDConfig

    torch.manual_seed(0)
    reader = open_dataset(make_blocks_dataset(tmp_path / "data", scenes=3))
    cfg = make_config("tiny")
    partial = LGD(LGDConfig(**{**cfg.__dict__, "vision_freeze": "partial"})).eval()
    frozen = LGD(cfg).eval()
    cache = tmp_path / "cache"
    prep = prepare(reader, partial, cache_dir=cache, show_progress=False)
    assert prep.prefix and prep.images is None
    assert prep.features.shape[1] == partial.core.vision.backbone.prefix_channels
    prepare(reader, frozen, cache_dir=cache, show_progress=False)
    assert len(list(cache.glob("features_*.paths.json"))) == 2  # one cache each: the keys differ

    batch = prep.batch(np.arange(2))
    assert "prefix" in batch and "patches" not in batch
    from lgdkit.imageio import read_image

    images = torch.stack([partial.core.letterbox(torch.from_numpy(read_image(reader[i].image)))[0][0]
                          for i in range(2)])
    with torch.no_grad():
        want = partial.core.encode_image(images)
    got = partial.batch_features(batch)
    assert torch.allclose(got, want, atol=2e-2)  # the cache is float16
    partial.train()
    loss, _ = partial.training_loss(batch)
    loss.backward()
    early, late = partial.core.vision.backbone.trainable_groups()
    assert all(p.grad is not None for m in late for p in m.parameters())
    assert all(p.grad is None for m in early for p in m.parameters())
