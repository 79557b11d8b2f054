"""LGD model: shapes, the contrastive loss (Proposition 1), scripting, save/load round trip."""

import numpy as np
import pytest
import torch

from lgdkit.model.config import GRASP_DIM, LGDConfig, make_config
from lgdkit.model.diffusion import (
    GaussianDiffusion,
    contrastive_loss,
    contrastive_unhinged,
    cosine_alpha_bar,
    gaussian_noise,
)


@pytest.fixture(scope="module")
def tiny_model():
    from lgdkit.model.lgd import LGD

    torch.manual_seed(0)
    return LGD(make_config("tiny")).eval()


def test_cosine_schedule_is_monotone_and_spans_signal_to_noise():
    ab = cosine_alpha_bar(1000)
    assert ab.shape == (1000,)
    assert torch.all(ab[1:] <= ab[:-1])
    assert ab[0] > 0.999 and ab[-1] < 1e-3


def test_noise_is_standard_normal_and_seeded():
    z = gaussian_noise(7, 100_000)
    assert abs(float(z.mean())) < 0.02 and abs(float(z.std()) - 1) < 0.02
    assert torch.equal(gaussian_noise(7, 10), gaussian_noise(7, 10))
    assert not torch.equal(gaussian_noise(7, 10), gaussian_noise(8, 10))
    assert not torch.equal(gaussian_noise(7, 10, 0), gaussian_noise(7, 10, 1))
    assert torch.equal(torch.jit.script(gaussian_noise)(7, 10), gaussian_noise(7, 10))


@pytest.mark.parametrize("t", [50, 300, 700])
def test_proposition_1_unhinged_contrastive_equals_beta2_error(t):
    # E_eps[ ||(sqrt(ab) x~0 - x_t)/sqrt(1-ab)||^2 - M ] = beta^2 ||x~0 - x0||^2, beta^2 = ab / (1 - ab)
    torch.manual_seed(t)
    d = GaussianDiffusion(1000)
    n = 200_000
    x0 = torch.rand(1, GRASP_DIM).repeat(n, 1) * 2 - 1
    x0_tilde = x0 + 0.3 * torch.randn(1, GRASP_DIM)
    tt = torch.full((n,), t)
    x_t = d.q_sample(x0, tt, torch.randn(n, GRASP_DIM))
    ab = d.ab(tt)
    lhs = contrastive_unhinged(x0_tilde, x_t, ab).mean()
    beta2 = float(ab[0] / (1 - ab[0]))
    rhs = beta2 * float((x0_tilde[0] - x0[0]).pow(2).sum())
    assert abs(float(lhs) - rhs) < 0.05 * rhs + 3 * (2 * GRASP_DIM / n) ** 0.5 * 4
    hinged = contrastive_loss(x0_tilde, x_t, ab)
    assert torch.all(hinged >= 0) and torch.all(hinged >= contrastive_unhinged(x0_tilde, x_t, ab))


def test_ddim_with_all_steps_and_exact_x0_recovers_x0():
    d = GaussianDiffusion(1000)
    x0 = torch.rand(3, GRASP_DIM) * 2 - 1
    x = torch.randn(3, GRASP_DIM)
    ts = d.ddim_timesteps(10)
    assert ts[0] == 1000 and ts[-1] == 1 and len(ts) == 10
    for i, t in enumerate(ts):
        x = d.ddim_step(x, x0, t, ts[i + 1] if i + 1 < len(ts) else 0)
    assert torch.allclose(x, x0, atol=1e-5)


@pytest.mark.parametrize("steps,ddpm", [(10, False), (3, False), (1, False), (1000, True)])
def test_sampler_coefficients_are_the_ddim_and_ddpm_steps(steps, ddpm):
    """The sampler applies x_prev = c0·x̂0 + ct·x_t + σ·noise with ``coefficients``: the same as the reference
    ``ddim_step`` / ``ddpm_step`` at every step."""
    d = GaussianDiffusion(1000)
    ts = list(range(1000, 0, -1)) if ddpm else d.ddim_timesteps(steps)
    coef = d.coefficients(ts, ddpm)
    g = torch.Generator().manual_seed(steps)
    for i in list(range(len(ts)))[:: max(1, len(ts) // 25)] + [len(ts) - 1]:
        t = ts[i]
        x, x0, noise = (torch.randn(4, GRASP_DIM, generator=g) for _ in range(3))
        if ddpm:
            want = d.ddpm_step(x, x0, t, noise)
        else:
            want = d.ddim_step(x, x0, t, ts[i + 1] if i + 1 < len(ts) else 0)
        inv, c0, ct, sigma = coef[i]
        assert inv == pytest.approx(1 / max(float(d.ab_at(t).sqrt()), 1e-4), rel=1e-6)
        assert torch.allclose(c0 * x0 + ct * x + sigma * noise, want, atol=1e-5)


@pytest.mark.parametrize("fused", [False, True])
@pytest.mark.parametrize("preset,overrides", [("tiny", {}), ("tiny", {"use_x0_tilde": False}),
                                              ("tiny", {"denoiser_local": True})])
def test_denoiser_condition_and_step_equal_forward(preset, overrides, fused):
    """The sampler's factored denoiser (loop-invariant terms once per query) is ``forward``, and so is it with
    its input layers fused for inference (``fuse_for_inference``)."""
    from lgdkit.model.lgd import Denoiser

    cfg = make_config(preset, **overrides)
    torch.manual_seed(1)
    den = Denoiser(cfg).eval()
    if fused:
        den.fuse_for_inference()
        assert den.fused and "fused_in_w" not in den.state_dict()  # a snapshot, not part of a checkpoint
    B, K, S = 2, 3, 4
    t = torch.tensor([1000, 700, 300, 1])
    x0_tilde, z_vl = torch.randn(B, GRASP_DIM), torch.randn(B, cfg.d_vl)
    per_step, per_query = den.condition(t, x0_tilde, z_vl)
    assert per_step.shape == (S, cfg.denoiser_hidden) and per_query.shape == (B, cfg.denoiser_hidden)
    for i in range(S):
        x, local = torch.randn(B * K, GRASP_DIM), torch.randn(B * K, cfg.d_model)
        cond = per_query.repeat_interleave(K, 0) + per_step[i]
        want = den(x, t[i].repeat(B * K), x0_tilde.repeat_interleave(K, 0), z_vl.repeat_interleave(K, 0), local)
        assert torch.allclose(den.step(x, cond, local), want, atol=1e-5)


@pytest.mark.parametrize("local", [False, True])
def test_fused_sampler_gives_the_unfused_samples_with_fewer_flops(local):
    """``fuse_for_inference``: the whole DDIM sampler (LGDHead.generate) gives the same grasp vectors and scores
    within float rounding, with fewer multiply-adds per step (FlopCounterMode counts, not timings)."""
    import copy

    from torch.utils.flop_counter import FlopCounterMode

    from lgdkit.model.lgd import LGDHead

    cfg = make_config("tiny", denoiser_local=local)
    torch.manual_seed(2)
    head = LGDHead(cfg, 64, 32, 16).eval()
    fused = copy.deepcopy(head)
    fused.denoiser.fuse_for_inference()
    patches, tokens = torch.randn(1, 64, 4, 4), torch.randn(1, 5, 32)
    mask = torch.ones(1, 5, dtype=torch.bool)
    flops = []
    with torch.no_grad():
        outs = []
        for h in (head, fused):
            with FlopCounterMode(display=False) as counter:
                outs.append(h.generate(patches, tokens, mask, 3, 5, 16, False))
            flops.append(counter.get_total_flops())
    (x0, scores, attn), (fx0, fscores, fattn) = outs
    assert torch.equal(attn, fattn)
    assert torch.allclose(fx0, x0, atol=1e-4) and torch.allclose(fscores, scores, atol=1e-4)
    assert flops[1] < flops[0]


def test_codec_round_trip_and_angle_periodicity(tiny_model):
    codec = tiny_model.core.codec
    g = torch.tensor([[10.0, 20.0, 15.0, 5.0, 0.3], [30.0, 40.0, 20.0, 8.0, -1.2]])
    back = codec.decode(codec.encode(g))
    assert torch.allclose(back, g, atol=1e-4)
    g2 = g.clone()
    g2[:, 4] += np.pi
    assert torch.allclose(codec.encode(g2), codec.encode(g), atol=1e-5)


def test_training_loss_shapes_and_gradients(tiny_model):
    model = tiny_model
    model.train()
    B, G = 3, 4
    batch = {"image": torch.randint(0, 255, (B, 3, 64, 64), dtype=torch.uint8),
             "prompt": ["grasp the red mug", "the knife by its handle", ""],
             "grasps": torch.rand(B, G, 5) * torch.tensor([64, 64, 20, 8, 1.0]),
             "grasp_mask": torch.tensor([[1, 1, 0, 0], [1, 0, 0, 0], [1, 1, 1, 1]], dtype=torch.bool)}
    loss, logs = model.training_loss(batch)
    assert loss.ndim == 0 and torch.isfinite(loss)
    assert {"l_diffusion", "l_contrastive", "loss"} <= set(logs)
    loss.backward()
    head_grads = [p.grad for p in model.core.head.parameters() if p.requires_grad]
    assert any(g is not None and g.abs().sum() > 0 for g in head_grads)
    # the frozen text encoder gets no gradient
    assert all(p.grad is None for p in model.core.text_encoder.parameters())
    model.zero_grad()
    model.eval()


def test_ablation_without_x0_tilde_has_no_contrastive_term():
    from lgdkit.model.lgd import LGD

    m = LGD(make_config("tiny", use_x0_tilde=False))
    batch = {"image": torch.zeros(2, 3, 64, 64, dtype=torch.uint8), "prompt": ["a", "b"],
             "grasps": torch.full((2, 1, 5), 20.0), "grasp_mask": torch.ones(2, 1, dtype=torch.bool)}
    _, logs = m.training_loss(batch)
    assert "l_contrastive" not in logs


def test_predict_maps_back_to_original_pixels_and_is_seeded(tiny_model):
    img = np.random.default_rng(0).integers(0, 255, (90, 200, 3), dtype=np.uint8)
    p1 = tiny_model.predict(img, "grasp the red mug", samples=5, steps=4, seed=3)
    p2 = tiny_model.predict(img, "grasp the red mug", samples=5, steps=4, seed=3)
    assert p1.grasps.shape == (5, 6) and p1.attention.shape == (90, 200)
    np.testing.assert_array_equal(p1.grasps, p2.grasps)
    assert np.all(np.diff(p1.grasps[:, 5]) <= 0)  # sorted by score
    # centres within the original image (the letterbox pad maps outside it only for padded regions)
    assert np.all(p1.grasps[:, 0] >= -1) and np.all(p1.grasps[:, 0] <= 201)
    assert np.all(p1.grasps[:, 4] >= -np.pi / 2) and np.all(p1.grasps[:, 4] < np.pi / 2)
    p3 = tiny_model.predict(img, "grasp the red mug", samples=5, steps=4, seed=4)
    assert not np.array_equal(p1.grasps, p3.grasps)


def test_the_prompt_cache_is_bounded_and_keeps_the_most_recently_used(tiny_model):
    from lgdkit.model.lgd import PROMPT_CACHE_SIZE, PromptCache

    cache, calls = PromptCache(3), []
    for p in "abcab":
        assert cache.get(p, lambda q: calls.append(q) or q.upper()) == p.upper()
    assert calls == ["a", "b", "c"]
    cache.get("d", str.upper)  # full: the least recently used ("c") goes
    assert len(cache) == 3 and "c" not in cache and all(p in cache for p in "abd")
    # the model's own: a batch of more prompts than it holds is still encoded right, and the cache stays bounded
    tiny_model.prompt_cache.clear()
    prompts = [f"grasp the object number {i}" for i in range(PROMPT_CACHE_SIZE + 6)]
    tokens, mask = tiny_model.encode_prompts(prompts)
    assert tokens.shape[0] == len(prompts) and len(tiny_model.prompt_cache) == PROMPT_CACHE_SIZE
    assert prompts[0] not in tiny_model.prompt_cache and prompts[-1] in tiny_model.prompt_cache
    one, one_mask = tiny_model.encode_prompt(prompts[0])
    assert torch.equal(tokens[0, : one.shape[1]], one[0]) and torch.equal(mask[0, : one.shape[1]], one_mask[0])


def test_decode_ranks_a_batch_like_each_query_and_keeps_sample_order_on_ties(tiny_model):
    """One decode-and-rank for predict (one query) and evaluation (a batch): best first, the first row is
    ``scores.argmax`` (ties keep the sample order), eager and scripted alike."""
    core = tiny_model.core
    x0 = torch.rand(3, 6, GRASP_DIM) * 2 - 1
    scores = torch.tensor([[0.1, 0.9, 0.9, 0.3, 0.9, 0.0], [0.5] * 6, [0.6, 0.2, 0.8, 0.4, 0.1, 0.7]])
    batch = core.decode(x0, scores)
    assert batch.shape == (3, 6, 6)
    assert torch.all(batch[..., 1:, 5] <= batch[..., :-1, 5])
    for i in range(3):
        one = core.decode(x0[i], scores[i])
        assert torch.equal(one, batch[i])
        assert torch.equal(one[0, :5], core.codec.decode(x0[i])[int(scores[i].argmax())])
    assert torch.equal(batch[0, :3, :5], core.codec.decode(x0[0])[[1, 2, 4]])  # the three 0.9s, in order
    assert torch.equal(batch[1, :, :5], core.codec.decode(x0[1]))  # all equal: sample order
    assert torch.equal(torch.jit.script(core).decode(x0, scores), batch)


@pytest.mark.slow
@pytest.mark.parametrize("variant", [{}, {"denoiser_local": True}, {"score_head": True}])
def test_scripted_core_matches_eager(tiny_model, variant):
    from lgdkit.model.lgd import LGD

    torch.manual_seed(0)
    core = LGD(make_config("tiny", **variant)).eval().core if variant else tiny_model.core
    scripted = torch.jit.script(core)
    img = torch.randint(0, 255, (50, 70, 3), dtype=torch.uint8)
    for ddpm, steps in [(False, 4), (True, 1000)]:
        g1, a1 = core.infer(img, "pick up the blue bottle", 1, steps, 3, ddpm)
        g2, a2 = scripted.infer(img, "pick up the blue bottle", 1, steps, 3, ddpm)
        assert torch.allclose(g1, g2, atol=1e-4) and torch.allclose(a1, a2, atol=1e-5)


def test_save_load_round_trip(tmp_path, tiny_model):
    from lgdkit.errors import ModelFileError
    from lgdkit.model.io import load_model, write_model_dir

    write_model_dir(tiny_model, tmp_path / "ckpt")
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == ["config.json", "model.safetensors"]
    loaded = load_model(tmp_path / "ckpt")
    img = np.full((64, 64, 3), 100, np.uint8)
    a = tiny_model.predict(img, "grasp the mug", samples=3, steps=3, seed=0).grasps
    b = loaded.predict(img, "grasp the mug", samples=3, steps=3, seed=0).grasps
    np.testing.assert_allclose(a, b, atol=1e-5)
    # frozen pretrained text weights are not stored
    from safetensors.torch import load_file

    assert not any(k.startswith("core.text_encoder.") for k in load_file(str(tmp_path / "ckpt/model.safetensors")))
    # corrupted files give ModelFileError
    (tmp_path / "ckpt/model.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(ModelFileError):
        load_model(tmp_path / "ckpt")
    (tmp_path / "ckpt/config.json").write_text("{")
    with pytest.raises(ModelFileError):
        load_model(tmp_path / "ckpt")
    with pytest.raises(ModelFileError):
        load_model(tmp_path / "nothing")


def test_config_rejects_unknown_fields():
    from lgdkit.errors import ModelFileError

    with pytest.raises(ModelFileError):
        LGDConfig.from_dict({"image_size": 224, "bogus": 1})


def test_grconvnet_baseline_head_trains_scripts_and_decodes_peaks():
    from lgdkit.model.lgd import LGD

    torch.manual_seed(0)
    m = LGD(make_config("tiny", head="grconvnet"))
    g = torch.tensor([[[32.0, 20.0, 12.0, 6.0, 0.4]]])
    tgt = m.core.head.targets(g, torch.ones(1, 1, dtype=torch.bool), 16, 16)
    assert tgt[0, 0].sum() > 0 and tgt[0, 0, 5, 8] == 1.0  # the pixel at the grasp centre is positive
    batch = {"image": torch.zeros(2, 3, 64, 64, dtype=torch.uint8), "prompt": ["a", "b"],
             "grasps": g.repeat(2, 1, 1), "grasp_mask": torch.ones(2, 1, dtype=torch.bool)}
    m.train()
    loss, logs = m.training_loss(batch)
    loss.backward()
    assert "l_quality" in logs and torch.isfinite(loss)
    m.eval()
    scripted = torch.jit.script(m.core)
    img = torch.randint(0, 255, (64, 64, 3), dtype=torch.uint8)
    a, _ = m.core.infer(img, "grasp", 0, 1, 3, False)
    b, _ = scripted.infer(img, "grasp", 0, 1, 3, False)
    assert a.shape == (3, 6) and torch.allclose(a, b, atol=1e-5)


def test_no_text_mode_ignores_the_prompt():
    from lgdkit.model.lgd import LGD

    torch.manual_seed(0)
    m = LGD(make_config("tiny", text="none")).eval()
    img = np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8)
    a = m.predict(img, "grasp the red mug", samples=3, steps=3, seed=1).grasps
    b = m.predict(img, "something else entirely", samples=3, steps=3, seed=1).grasps
    np.testing.assert_array_equal(a, b)
    batch = {"image": torch.zeros(2, 3, 64, 64, dtype=torch.uint8), "prompt": ["", ""],
             "grasps": torch.full((2, 1, 5), 20.0), "grasp_mask": torch.ones(2, 1, dtype=torch.bool)}
    loss, _ = m.training_loss(batch)
    assert torch.isfinite(loss)
    # and the prompt does matter with text (same weights otherwise random): outputs differ
    t = LGD(make_config("tiny")).eval()
    assert not np.array_equal(t.predict(img, "grasp the red mug", samples=3, steps=3, seed=1).grasps,
                              t.predict(img, "something else entirely", samples=3, steps=3, seed=1).grasps)


def test_attention_loss_is_the_kl_to_the_grasp_centre_histogram():
    from lgdkit.model.lgd import LGD

    m = LGD(make_config("tiny", lambda_attention=1.0))
    head = m.core.head
    g = head.grid  # 4 x 4 patches of 16 px at 64 px
    # two grasps in patch (row 1, col 2), one in patch (row 3, col 0), one masked out
    grasps = torch.tensor([[[40.0, 20, 10, 5, 0], [36.0, 30, 10, 5, 0], [5.0, 60, 10, 5, 0], [60.0, 60, 1, 1, 0]]])
    gmask = torch.tensor([[True, True, True, False]])
    p = torch.zeros(1, g * g)
    p[0, 1 * g + 2], p[0, 3 * g + 0] = 2 / 3, 1 / 3
    assert head.attention_loss(p, grasps, gmask, 64.0).item() == pytest.approx(0.0, abs=1e-5)
    uniform = torch.full((1, g * g), 1 / (g * g))
    kl = (2 / 3) * np.log((2 / 3) * 16) + (1 / 3) * np.log((1 / 3) * 16)
    assert head.attention_loss(uniform, grasps, gmask, 64.0).item() == pytest.approx(kl, rel=1e-5)
    # samples without grasps do not count
    both = head.attention_loss(torch.cat([p, uniform]), torch.cat([grasps, grasps]),
                               torch.cat([gmask, torch.zeros_like(gmask)]), 64.0)
    assert both.item() == pytest.approx(0.0, abs=1e-5)
    batch = {"image": torch.zeros(1, 3, 64, 64, dtype=torch.uint8), "prompt": ["a"], "grasps": grasps,
             "grasp_mask": gmask}
    _, logs = m.training_loss(batch)
    assert logs["l_attention"] > 0
    _, logs = LGD(make_config("tiny")).training_loss(batch)
    assert "l_attention" not in logs  # off unless configured (the paper's loss)


def test_alignment_loss_pairs_each_prompt_with_its_grasp_region():
    """``lambda_align``'s InfoNCE: low when each sample's image tokens at its grasp centres match its own
    prompt, high when they match another's; a prompt (nearly) the same as a sample's own is no negative."""
    from lgdkit.model.lgd import LGD

    torch.manual_seed(0)
    m = LGD(make_config("tiny", lambda_align=1.0))
    head = m.core.head
    g, B, L = head.grid, 4, 3
    tokens = torch.randn(B, L, head.text_proj[0].in_features)
    mask = torch.ones(B, L, dtype=torch.bool)
    with torch.no_grad():
        text = head.text_proj(tokens).mean(1)  # [B, d]
    cells = [(0, 1), (2, 3), (3, 0), (1, 1)]  # each sample's grasp cell (row, col)
    grasps = torch.tensor([[[(c + 0.5) * 16, (r + 0.5) * 16, 10, 5, 0]] for r, c in cells])
    gmask = torch.ones(B, 1, dtype=torch.bool)

    def fmap_of(vectors):
        f = torch.zeros(B, text.shape[1], g, g)
        for i, (r, c) in enumerate(cells):
            f[i, :, r, c] = vectors[i]
        return f

    matched = head.alignment_loss(fmap_of(text), tokens, mask, grasps, gmask, 64.0, 0.01).item()
    swapped = head.alignment_loss(fmap_of(text.roll(1, 0)), tokens, mask, grasps, gmask, 64.0, 0.01).item()
    assert matched < 0.05 < np.log(B) < swapped
    # two samples with the same prompt: neither is the other's negative
    same = tokens.clone()
    same[1] = same[0]
    with torch.no_grad():
        text_same = head.text_proj(same).mean(1)
    assert head.alignment_loss(fmap_of(text_same), same, mask, grasps, gmask, 64.0, 0.01).item() < 0.05
    # samples without grasps do not count; fewer than two that do: no term
    none = torch.zeros_like(gmask)
    none[0] = True
    assert head.alignment_loss(fmap_of(text), tokens, mask, grasps, none, 64.0, 0.07).item() == 0.0
    batch = {"image": torch.zeros(B, 3, 64, 64, dtype=torch.uint8), "prompt": ["a mug", "a drill", "a cup", "a pen"],
             "grasps": grasps, "grasp_mask": gmask}
    _, logs = m.training_loss(batch)
    assert logs["l_align"] > 0
    _, logs = LGD(make_config("tiny")).training_loss(batch)
    assert "l_align" not in logs  # off unless configured


def test_score_loss_labels_each_sample_with_the_success_test():
    from lgdkit.geometry import success_any
    from lgdkit.model.lgd import LGD

    torch.manual_seed(0)
    m = LGD(make_config("tiny", score_head=True, samples=6)).eval()
    m.stage = "scorer"
    batch = {"image": torch.randint(0, 255, (2, 3, 64, 64), dtype=torch.uint8), "prompt": ["a", "b"],
             "grasps": torch.zeros(2, 1, 5), "grasp_mask": torch.zeros(2, 1, dtype=torch.bool), "seed": 7}
    patches, tokens, mask = m._inputs(batch)
    head = m.core.head
    _, attn, z_vl, fmap = head.denoise(patches, tokens, mask, 7, m.cfg.steps, 6, False)
    x0 = torch.rand(2, 6, 6) * 1.2 - 0.6  # the sampler's draws, made well-formed rectangles
    head.denoise = lambda *args: (x0, attn, z_vl, fmap)
    g = m.core.codec.decode(x0).numpy()
    # query 0's ground truth is its own samples 0 and 3 (those two succeed, maybe others near them);
    # query 1's is a rectangle far outside the image (none succeeds)
    batch["gt_all"] = [g[0, [0, 3]], np.array([[500.0, 500, 10, 5, 0]])]
    expected = success_any(g[0], g[0, [0, 3]])
    assert expected[0] and expected[3]
    loss, logs = m(batch)  # forward() dispatches on the stage
    assert logs["positive_rate"] == pytest.approx(expected.sum() / 12)
    assert logs["any_of_k"] == pytest.approx(0.5)
    loss.backward()
    assert all(p.grad is not None for p in m.core.head.scorer.parameters())
    assert all(p.grad is None for p in m.core.head.denoiser.parameters())  # the sampler ran without grad


def test_learned_ranking_orders_by_the_scorer():
    from lgdkit.model.lgd import LGD

    class Rightmost(torch.nn.Module):  # a scorer that only likes grasps far to the right
        def forward(self, x0, z_vl, fmap, a, density):
            return 10 * x0[..., 0]

    m = LGD(make_config("tiny", score_head=True)).eval()
    head = m.core.head
    head.scorer = Rightmost()
    x0 = torch.zeros(1, 5, 6)
    x0[0, :, 0] = torch.tensor([-0.5, 0.8, 0.0, 0.3, -0.9])
    x0[0, :, 1] = -0.75  # the top row of patches
    attn = torch.zeros(1, head.grid ** 2)
    attn[0, 0] = 1.0  # the heuristic would prefer the top-left sample
    s = head.rank(x0, attn, torch.zeros(1, m.cfg.d_vl), torch.zeros(1, m.cfg.d_model, head.grid, head.grid))
    assert torch.allclose(s, torch.sigmoid(10 * x0[..., 0]))
    assert torch.argsort(s[0], descending=True).tolist() == [1, 3, 2, 0, 4]
    plain = LGD(make_config("tiny")).eval().core.head
    assert plain.rank(x0, attn, torch.zeros(1, 1), torch.zeros(1, 1, 1, 1)).argmax().item() == 4
