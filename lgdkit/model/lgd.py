"""The LGD model: vision + text encoders, ALBEF-style fusion, attention-derived x̃0, and an x0-predicting
diffusion denoiser f(x_t, t, x̃0, z_vl) over grasp vectors (see ``config.py`` for the parameterisation).

Two layers:
- ``LGDCore`` (``torch.jit.script``-able): everything on the inference path, image pre-processing and grasp
  post-processing included. ``LGDCore.infer(image, prompt, seed, steps, samples, ddpm)`` is what the
  TorchScript export runs.
- ``LGD`` (Python): the contract ``loss, logs = model.training_loss(batch)`` and
  ``pred = model.predict(image, prompt, ...)``; it owns an ``LGDCore`` and adds caching and numpy I/O.

Shapes: B batch, K samples per query, N = gh·gw image patches (196 at 224 px), L text tokens, D = 6.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import List, Optional, Tuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from lgdkit.model.config import GRASP_DIM, LGDConfig
from lgdkit.model.diffusion import GaussianDiffusion, contrastive_loss, gaussian_noise
from lgdkit.model.letterbox import letterbox, letterbox_fit

log = logging.getLogger(__name__)


class GraspCodec(nn.Module):
    """Pixel grasps [..., 5] (x, y, w, h, θ) on the S×S model input <-> grasp vectors [..., 6] in [-1, 1]."""

    def __init__(self, image_size: int, size_max_frac: float):
        super().__init__()
        self.S = float(image_size)
        self.size_max = float(image_size) * size_max_frac

    def encode(self, g: Tensor) -> Tensor:
        x = g[..., 0] / self.S * 2 - 1
        y = g[..., 1] / self.S * 2 - 1
        w = (g[..., 2] / self.size_max).clamp(0.0, 1.0) * 2 - 1
        h = (g[..., 3] / self.size_max).clamp(0.0, 1.0) * 2 - 1
        return torch.stack([x, y, w, h, torch.cos(2 * g[..., 4]), torch.sin(2 * g[..., 4])], dim=-1)

    def decode(self, v: Tensor) -> Tensor:
        v = v.clamp(-1.0, 1.0)
        x = (v[..., 0] + 1) / 2 * self.S
        y = (v[..., 1] + 1) / 2 * self.S
        w = (v[..., 2] + 1) / 2 * self.size_max
        h = (v[..., 3] + 1) / 2 * self.size_max
        theta = 0.5 * torch.atan2(v[..., 5], v[..., 4])
        # normalise to [-pi/2, pi/2)
        theta = torch.remainder(theta + math.pi / 2, math.pi) - math.pi / 2
        return torch.stack([x, y, w, h, theta], dim=-1)


def timestep_embedding(t: Tensor, dim: int) -> Tensor:
    """Sinusoidal embedding of integer timesteps t [B] -> [B, dim]."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = t.float().unsqueeze(-1) * freqs.unsqueeze(0)
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


def mlp(d_in: int, d_hidden: int, d_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_hidden), nn.SiLU(), nn.Linear(d_hidden, d_out))


class FusionLayer(nn.Module):
    """One ALBEF multimodal layer: text self-attention, cross-attention (text -> image patches), FFN.

    Pre-LayerNorm. Returns the text stream and the cross-attention weights [B, L, N] (head-averaged).
    """

    def __init__(self, d: int, heads: int, dropout: float):
        super().__init__()
        self.n1 = nn.LayerNorm(d)
        self.self_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.n2 = nn.LayerNorm(d)
        self.n_img = nn.LayerNorm(d)
        self.cross_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.n3 = nn.LayerNorm(d)
        self.ffn = nn.Sequential(nn.Linear(d, 4 * d), nn.GELU(), nn.Dropout(dropout), nn.Linear(4 * d, d))
        self.drop = nn.Dropout(dropout)

    def forward(self, text: Tensor, text_pad: Tensor, img: Tensor) -> Tuple[Tensor, Tensor]:
        h = self.n1(text)
        a, _ = self.self_attn(h, h, h, key_padding_mask=text_pad, need_weights=False)
        text = text + self.drop(a)
        h = self.n2(text)
        kv = self.n_img(img)
        a, w = self.cross_attn(h, kv, kv, need_weights=True, average_attn_weights=True)
        text = text + self.drop(a)
        text = text + self.drop(self.ffn(self.n3(text)))
        assert w is not None
        return text, w


class Denoiser(nn.Module):
    """f(x_t, t, x̃0, z_vl*) -> x̂0, built from the paper's MLPs (Eqs. 6-9): z_ts = MLP(t) [d_ts],
    z_vl = MLP(z_vl*) [d_vl], z_df = MLP(x_t) [d_df], plus z_est = MLP(x̃0) [d_df] (the paper's x̃0 input),
    concatenated and decoded by a residual MLP to x̂0 [D]."""

    def __init__(self, cfg: LGDConfig):
        super().__init__()
        self.weight_read_directly = ["inp"]  # ``condition``/``step`` slice ``inp.weight`` (export keeps it fp32)
        self.d_ts = cfg.d_ts
        self.d_vlp = cfg.d_vlp
        self.d_df = cfg.d_df
        self.use_x0_tilde = cfg.use_x0_tilde
        self.use_local = cfg.denoiser_local
        self.ts = mlp(cfg.d_ts, cfg.d_ts * 4, cfg.d_ts)
        self.vl = mlp(cfg.d_vl, cfg.d_vlp, cfg.d_vlp)
        self.df = mlp(GRASP_DIM, cfg.d_df, cfg.d_df)
        self.est = mlp(GRASP_DIM, cfg.d_df, cfg.d_df)
        self.loc = mlp(cfg.d_model, cfg.d_df, cfg.d_df) if cfg.denoiser_local else nn.Identity()
        d_in = cfg.d_ts + cfg.d_vlp + cfg.d_df + (cfg.d_df if cfg.use_x0_tilde else 0)
        d_in += cfg.d_df if cfg.denoiser_local else 0
        hid = cfg.denoiser_hidden
        self.inp = nn.Linear(d_in, hid)
        self.blocks = nn.ModuleList(
            [nn.Sequential(nn.LayerNorm(hid), nn.Linear(hid, hid), nn.SiLU(), nn.Linear(hid, hid))
             for _ in range(cfg.denoiser_layers)]
        )
        self.out = nn.Sequential(nn.LayerNorm(hid), nn.Linear(hid, GRASP_DIM))
        # the sampler's fused input layers (``fuse_for_inference``; empty and unused until then, not saved)
        self.fused = False
        for name in ("fused_in_w", "fused_in_b", "fused_mid_w", "fused_mid_b"):
            self.register_buffer(name, torch.zeros(0), persistent=False)

    @torch.no_grad()
    def fuse_for_inference(self) -> None:
        """Fold the sampler's per-step input layers into fewer, larger ones (for inference: the fused weights
        are a snapshot, training the layers afterwards does not update them). In :meth:`step`, x_t and the
        local features each go through their MLP (Linear, SiLU, Linear) and then through their slice of
        ``inp``: the second Linear and the slice are one linear map, so their product is precomputed
        (``fused_mid_w``, its bias joins the per-query term), and the two first Linears become one
        block-diagonal Linear over [x_t, local] (``fused_in_w``): four matmuls a step become two, with the
        same arithmetic up to float rounding (products computed in float64)."""
        w = self.inp.weight.double()
        o = self.d_ts + self.d_vlp
        mlps, slices = [self.df], [w[:, o:o + self.d_df]]
        if self.use_local:
            mlps.append(self.loc)
            slices.append(w[:, w.shape[1] - self.d_df:])
        first = [m[0] for m in mlps]
        second = [m[2] for m in mlps]
        dtype = self.inp.weight.dtype
        self.fused_in_w = torch.block_diag(*[f.weight.double() for f in first]).to(dtype)
        self.fused_in_b = torch.cat([f.bias.double() for f in first]).to(dtype)
        self.fused_mid_w = torch.cat([sl @ l.weight.double() for sl, l in zip(slices, second)], 1).to(dtype)
        self.fused_mid_b = torch.stack([sl @ l.bias.double() for sl, l in zip(slices, second)]).sum(0).to(dtype)
        self.fused = True

    def forward(self, x_t: Tensor, t: Tensor, x0_tilde: Tensor, z_vl: Tensor, local: Tensor) -> Tensor:
        parts = [self.ts(timestep_embedding(t, self.d_ts)), self.vl(z_vl), self.df(x_t)]
        if self.use_x0_tilde:
            parts.append(self.est(x0_tilde))
        if self.use_local:
            parts.append(self.loc(local))
        h = self.inp(torch.cat(parts, dim=-1))
        for blk in self.blocks:
            h = h + blk(h)
        return self.out(h)

    def condition(self, t: Tensor, x0_tilde: Tensor, z_vl: Tensor) -> Tuple[Tensor, Tensor]:
        """The sampler's loop-invariant part of ``inp``: ``forward``'s first layer is linear in its concatenated
        inputs, so the parts that do not depend on x_t are computed once per query, not once per sample and
        step. t [S] (the sampler's timesteps), x0_tilde [B, 6], z_vl [B, ℓ] -> (per step [S, hid], per query
        [B, hid], bias included)."""
        w = self.inp.weight
        o = self.d_ts
        per_step = F.linear(self.ts(timestep_embedding(t, self.d_ts)), w[:, :o])
        per_query = F.linear(self.vl(z_vl), w[:, o:o + self.d_vlp], self.inp.bias)
        o += self.d_vlp + self.d_df
        if self.use_x0_tilde:
            per_query = per_query + F.linear(self.est(x0_tilde), w[:, o:o + self.d_df])
        if self.fused:
            per_query = per_query + self.fused_mid_b
        return per_step, per_query

    def step(self, x_t: Tensor, cond: Tensor, local: Tensor) -> Tensor:
        """= ``forward`` given ``cond`` [R, hid] (a row of :meth:`condition`'s per-step part plus its query's
        per-query part): x_t [R, 6], local [R, d] -> x̂0 [R, 6]."""
        if self.fused:  # fuse_for_inference: two matmuls instead of four
            z = torch.cat([x_t, local], dim=-1) if self.use_local else x_t
            h = torch.addmm(cond, F.silu(torch.addmm(self.fused_in_b, z, self.fused_in_w.t())),
                            self.fused_mid_w.t())
            for blk in self.blocks:
                h = h + blk(h)
            return self.out(h)
        w = self.inp.weight
        o = self.d_ts + self.d_vlp
        h = torch.addmm(cond, self.df(x_t), w[:, o:o + self.d_df].t())
        if self.use_local:
            o = w.shape[1] - self.d_df
            h = torch.addmm(h, self.loc(local), w[:, o:].t())
        for blk in self.blocks:
            h = h + blk(h)
        return self.out(h)


class Scorer(nn.Module):
    """lgdkit's learned ranking (``score_head``): the logit of P(success | sample, query) for each of the K
    denoised samples. It reads the sample (x0, jaw tips), the query's joint vector z_vl*, the image tokens at
    the centre and at both jaw tips (what lies under and beside the fingers), their product with the query
    (does this match the prompt?), and the heuristic's two factors (attention at the centre, agreement among
    the samples), so it can only add to them. Trained on the frozen model's own sampler outputs
    (``LGD.score_loss``, ``lgdkit train --stage scorer``)."""

    def __init__(self, cfg: LGDConfig):
        super().__init__()
        d, h = cfg.d_model, cfg.score_hidden
        self.size_max_frac = cfg.size_max_frac
        self.q = nn.Linear(cfg.d_vl, h)
        self.loc = nn.Linear(3 * d, h)
        self.g = mlp(GRASP_DIM + 4, h, h)
        self.out = nn.Sequential(nn.LayerNorm(4 * h), nn.Linear(4 * h, h), nn.SiLU(), nn.Linear(h, h), nn.SiLU(),
                                 nn.Linear(h, 1))

    def forward(self, x0: Tensor, z_vl: Tensor, fmap: Tensor, a: Tensor, density: Tensor) -> Tensor:
        """x0 [B, K, 6], z_vl [B, ℓ], fmap [B, d, g, g], a and density [B, K] -> logits [B, K]."""
        B, K = x0.shape[0], x0.shape[1]
        theta = 0.5 * torch.atan2(x0[..., 5], x0[..., 4])
        half = (x0[..., 2] + 1) / 2 * self.size_max_frac  # half the opening, in [-1, 1] image units
        u = torch.stack([torch.cos(theta), -torch.sin(theta)], -1) * half.unsqueeze(-1)  # opening axis
        ctr = x0[..., :2]
        pts = torch.cat([ctr, ctr - u, ctr + u], dim=1).clamp(-1.0, 1.0).unsqueeze(1)  # [B, 1, 3K, 2]
        f = F.grid_sample(fmap, pts, mode="bilinear", align_corners=False).squeeze(2)  # [B, d, 3K]
        f = f.reshape(B, fmap.shape[1], 3, K).permute(0, 3, 2, 1).reshape(B, K, 3 * fmap.shape[1])
        q = self.q(z_vl).unsqueeze(1).expand(B, K, self.q.out_features)
        loc = self.loc(f)
        stats = torch.stack([a, torch.log(a.clamp(min=1e-4)), density, torch.log(density.clamp(min=1e-4))], -1)
        g = self.g(torch.cat([x0, stats], dim=-1))
        return self.out(torch.cat([q * loc, q, loc, g], dim=-1)).squeeze(-1)


class NoScorer(nn.Module):
    """Stands in for ``Scorer`` when ``score_head`` is off (keeps the scripted graph one shape)."""

    def forward(self, x0: Tensor, z_vl: Tensor, fmap: Tensor, a: Tensor, density: Tensor) -> Tensor:
        return torch.zeros_like(a)


class LGDHead(nn.Module):
    """Fusion + x̃0 + denoiser: everything trained on top of the (possibly frozen) encoders."""

    def __init__(self, cfg: LGDConfig, vision_channels: int, text_dim: int, vision_stride: int):
        super().__init__()
        d = cfg.d_model
        self.use_text = cfg.text != "none"
        self.grid = cfg.image_size // vision_stride  # the side of the vision encoder's patch grid
        n = self.grid * self.grid
        self.img_proj = nn.Sequential(nn.Linear(vision_channels, d), nn.LayerNorm(d))
        self.img_pos = nn.Parameter(torch.randn(1, n, d) * 0.02)
        self.img_layers = nn.ModuleList(
            [nn.TransformerEncoderLayer(d, cfg.n_heads, 4 * d, cfg.dropout, batch_first=True, norm_first=True)
             for _ in range(cfg.image_layers)]
        )
        # (ii-b): text token states -> d (the paper's MLP after the text encoder)
        self.text_proj = mlp(text_dim, d, d)
        self.query = nn.Parameter(torch.randn(1, 1, d) * 0.02)  # the no-text mode's only "text" token
        self.fusion = nn.ModuleList([FusionLayer(d, cfg.n_heads, cfg.dropout) for _ in range(cfg.fusion_layers)])
        self.norm = nn.LayerNorm(d)
        self.z_vl = mlp(2 * d, cfg.d_vl, cfg.d_vl)
        self.est_head = mlp(2 * d, d, 4)  # x̃0's w, h, cos 2θ, sin 2θ from attention-pooled features
        ys = (torch.arange(self.grid, dtype=torch.float32) + 0.5) / self.grid * 2 - 1
        yy, xx = torch.meshgrid(ys, ys, indexing="ij")
        self.register_buffer("patch_xy", torch.stack([xx.flatten(), yy.flatten()], -1), persistent=False)
        self.denoiser = Denoiser(cfg)
        self.diffusion = GaussianDiffusion(cfg.T)
        self.T = cfg.T
        self.score_sigma = cfg.score_sigma
        self.use_scorer = cfg.score_head
        self.scorer = Scorer(cfg) if cfg.score_head else NoScorer()

    def fuse(self, patches: Tensor, text_tokens: Tensor,
             text_mask: Tensor) -> Tuple[Tensor, Tensor, Tensor, Tensor]:
        """patches [B, C, gh, gw], text_tokens [B, L, Dt], text_mask [B, L] (True = real token) ->
        attention [B, N] (the guiding region, sums to 1), z_vl* [B, ℓ], x̃0 [B, 6], and the image token map
        [B, d, gh, gw] the denoiser reads local features from."""
        B = patches.shape[0]
        img = self.img_proj(patches.flatten(2).transpose(1, 2)) + self.img_pos
        for layer in self.img_layers:
            img = layer(img)
        if self.use_text:
            text = self.text_proj(text_tokens)
            pad = text_mask.to(torch.int64) == 0
        else:
            text = self.query.expand(B, 1, self.query.shape[-1])
            pad = torch.zeros(B, 1, dtype=torch.bool, device=patches.device)
        attn = torch.zeros(B, img.shape[1], device=patches.device)
        for layer in self.fusion:
            text, w = layer(text, pad, img)
            attn = w[:, 0]  # the [CLS] query's attention over patches, last layer
        cls = self.norm(text[:, 0])
        pooled = torch.bmm(attn.unsqueeze(1), img).squeeze(1)
        feats = torch.cat([cls, pooled], dim=-1)
        z_vl = self.z_vl(feats)
        centre = attn @ self.patch_xy  # soft-argmax of the attention map, in [-1, 1]
        x0_tilde = torch.cat([centre, torch.tanh(self.est_head(feats))], dim=-1)
        fmap = img.transpose(1, 2).reshape(B, img.shape[2], self.grid, self.grid)
        return attn, z_vl, x0_tilde, fmap

    def local_features_at(self, fmap: Tensor, x_t: Tensor, inv_sqrt_ab: float) -> Tensor:
        """= ``local_features`` at one timestep for every row, given 1 / max(sqrt(ᾱ_t), 1e-4)."""
        B = fmap.shape[0]
        R = x_t.shape[0] // B
        xy = (x_t[:, :2] * inv_sqrt_ab).clamp(-1.0, 1.0).reshape(B, 1, R, 2)
        f = F.grid_sample(fmap, xy, mode="bilinear", align_corners=False)  # [B, d, 1, R]
        return f.squeeze(2).transpose(1, 2).reshape(B * R, fmap.shape[1])

    def local_features(self, fmap: Tensor, x_t: Tensor, ab: Tensor) -> Tensor:
        """Image features [B*R, d] at each noisy grasp's centre rescaled to x0's scale (x_t / sqrt(ᾱ_t),
        clamped to the image): "look where you are". x_t [B*R, 6] (rows grouped per query), ab [B*R, 1]."""
        B = fmap.shape[0]
        R = x_t.shape[0] // B
        xy = (x_t[:, :2] / ab.sqrt().clamp(min=1e-4)).clamp(-1.0, 1.0).reshape(B, 1, R, 2)
        f = F.grid_sample(fmap, xy, mode="bilinear", align_corners=False)  # [B, d, 1, R]
        return f.squeeze(2).transpose(1, 2).reshape(B * R, fmap.shape[1])

    @torch.jit.unused
    def centre_counts(self, grasps: Tensor, gmask: Tensor, size: float) -> Tensor:
        """How many of each sample's ground-truth grasps (grasps [B, G, 5] in model-input pixels, gmask [B, G])
        are centred in each cell of the patch grid: [B, N]."""
        g = self.grid
        ix = (grasps[..., 0] / size * g).floor().long().clamp(0, g - 1)
        iy = (grasps[..., 1] / size * g).floor().long().clamp(0, g - 1)
        p = torch.zeros(grasps.shape[0], g * g, device=grasps.device)
        return p.scatter_add_(1, iy * g + ix, gmask.float())

    @torch.jit.unused
    def attention_loss(self, attn: Tensor, grasps: Tensor, gmask: Tensor, size: float) -> Tensor:
        """Cross-entropy H(p, attn) - H(p) (= KL(p || attn) >= 0) between the guiding region attn [B, N] and p,
        the histogram of the ground-truth grasp centres (grasps [B, G, 5] in model-input pixels, gmask [B, G])
        over the patch grid; samples without grasps do not count."""
        p = self.centre_counts(grasps, gmask, size)
        n = p.sum(1, keepdim=True)
        valid = (n[:, 0] > 0).float()
        p = p / n.clamp(min=1.0)
        kl = (p * (p.clamp(min=1e-12).log() - attn.clamp(min=1e-6).log())).sum(1)
        return (kl * valid).sum() / valid.sum().clamp(min=1.0)

    @torch.jit.unused
    def alignment_loss(self, fmap: Tensor, tokens: Tensor, mask: Tensor, grasps: Tensor, gmask: Tensor,
                       size: float, tau: float) -> Tensor:
        """InfoNCE between each sample's prompt and its image tokens at its ground-truth grasp centres
        (``LGDConfig.lambda_align``); samples without grasps do not count."""
        p = self.centre_counts(grasps, gmask, size)
        valid = p.sum(1) > 0
        if int(valid.sum()) < 2:
            return fmap.new_zeros(())
        p = p[valid] / p[valid].sum(1, keepdim=True)
        region = F.normalize(torch.einsum("bn,bdn->bd", p, fmap[valid].flatten(2)), dim=-1)
        m = mask[valid].float().unsqueeze(-1)
        text = F.normalize((self.text_proj(tokens[valid]) * m).sum(1) / m.sum(1).clamp(min=1.0), dim=-1)
        with torch.no_grad():
            raw = F.normalize((tokens[valid] * m).sum(1), dim=-1)
            same = (raw @ raw.T) > 0.9
            same.fill_diagonal_(False)
        logits = (region @ text.T / tau).masked_fill(same, float("-inf"))
        target = torch.arange(logits.shape[0], device=fmap.device)
        return 0.5 * (F.cross_entropy(logits, target) + F.cross_entropy(logits.T, target))

    @torch.jit.unused
    def training_loss(self, patches: Tensor, tokens: Tensor, mask: Tensor, grasps: Tensor, gmask: Tensor,
                      codec: GraspCodec, cfg: LGDConfig) -> Tuple[Tensor, dict]:
        """L = L_diffusion (MSE on x0) + λ·L_contrastive [+ λ_att·L_attention]; see ``LGD.training_loss``."""
        attn, z_vl, x0_tilde, fmap = self.fuse(patches, tokens, mask)

        valid = gmask.any(dim=1)
        B, R = patches.shape[0], max(1, cfg.diffusion_repeats)
        # one random ground-truth grasp per (sample, repeat): x0 ~ q(x0 | image, prompt)
        probs = gmask.float() + (~valid).float().unsqueeze(1)  # rows without grasps: anything, masked below
        idx = torch.multinomial(probs, R, replacement=True)  # [B, R]
        g = torch.gather(grasps, 1, idx.unsqueeze(-1).expand(B, R, 5))  # [B, R, 5]
        x0 = codec.encode(g).reshape(B * R, GRASP_DIM)
        w = valid.float().repeat_interleave(R)  # [B*R]
        t = torch.randint(1, cfg.T + 1, (B * R,), device=patches.device)
        eps = torch.randn_like(x0)
        x_t = self.diffusion.q_sample(x0, t, eps)
        est = x0_tilde.repeat_interleave(R, dim=0)
        z = z_vl.repeat_interleave(R, dim=0)
        local = self.local_features(fmap, x_t, self.diffusion.ab(t))
        x0_hat = self.denoiser(x_t, t, est, z, local)
        denom = w.sum().clamp(min=1.0)
        l_diff = ((x0_hat - x0).pow(2).mean(-1) * w).sum() / denom
        logs = {"l_diffusion": float(l_diff.detach())}
        loss = l_diff
        if cfg.use_x0_tilde and cfg.lambda_contrastive > 0:
            if cfg.contrastive_t == "T":
                t_c = torch.full_like(t, cfg.T)
                x_c = self.diffusion.q_sample(x0, t_c, eps)
            elif cfg.contrastive_t == "late":
                t_c = torch.randint(cfg.T // 2, cfg.T + 1, t.shape, device=t.device)
                x_c = self.diffusion.q_sample(x0, t_c, torch.randn_like(x0))
            else:
                t_c, x_c = t, x_t
            l_con = (contrastive_loss(est, x_c, self.diffusion.ab(t_c)) * w).sum() / denom
            loss = loss + cfg.lambda_contrastive * l_con
            logs["l_contrastive"] = float(l_con.detach())
        if cfg.lambda_align > 0 and self.use_text:
            l_al = self.alignment_loss(fmap, tokens, mask, grasps, gmask, float(cfg.image_size), cfg.align_tau)
            loss = loss + cfg.lambda_align * l_al
            logs["l_align"] = float(l_al.detach())
        if cfg.lambda_attention > 0:
            l_att = self.attention_loss(attn, grasps, gmask, float(cfg.image_size))
            loss = loss + cfg.lambda_attention * l_att
            logs["l_attention"] = float(l_att.detach())
        with torch.no_grad():
            logs["x0_tilde_err"] = float((((est - x0) ** 2).mean(-1) * w).sum() / denom)
        logs["loss"] = float(loss.detach())
        return loss, logs

    def generate(self, patches: Tensor, tokens: Tensor, mask: Tensor, seed: int, steps: int, samples: int,
               ddpm: bool) -> Tuple[Tensor, Tensor, Tensor]:
        """-> grasp vectors [B, K, 6], scores [B, K], attention [B, N]. Features are computed once per query;
        the K samples of all B queries run through the denoiser together at every step."""
        x0, attn, z_vl, fmap = self.denoise(patches, tokens, mask, seed, steps, samples, ddpm)
        return x0, self.rank(x0, attn, z_vl, fmap), attn

    def denoise(self, patches: Tensor, tokens: Tensor, mask: Tensor, seed: int, steps: int, samples: int,
                ddpm: bool) -> Tuple[Tensor, Tensor, Tensor, Tensor]:
        """The sampler: -> grasp vectors [B, K, 6], attention [B, N], z_vl* [B, ℓ], image tokens [B, d, g, g]."""
        attn, z_vl, x0_tilde, fmap = self.fuse(patches, tokens, mask)
        B = patches.shape[0]
        K = samples
        D = x0_tilde.shape[-1]
        n = B * K * D
        x = gaussian_noise(seed, n, 0).to(patches.device).reshape(B * K, D)
        x0_hat = x
        if ddpm:
            ts = list(range(self.T, 0, -1))
        else:
            ts = self.diffusion.ddim_timesteps(steps)
        # Everything that does not depend on x_t is computed before the loop, for all steps at once: the
        # denoiser's timestep and query terms, and the sampler's coefficients (as floats, so that each step is a
        # few large [B*K, ...] ops and no small tensor work).
        t_all = torch.tensor(ts, dtype=torch.int64, device=patches.device)
        per_step, per_query = self.denoiser.condition(t_all, x0_tilde, z_vl)
        per_query = per_query.unsqueeze(1).expand(B, K, per_query.shape[-1]).reshape(B * K, -1)
        # DDIM's few steps: every step's conditioning [S, B*K, hid] in one op (DDPM's 1000: per step)
        cond = per_step.unsqueeze(1) + per_query.unsqueeze(0) if not ddpm else per_step
        coef = self.diffusion.coefficients(ts, ddpm)
        for i in range(len(ts)):
            c = coef[i]
            local = self.local_features_at(fmap, x, c[0])
            cond_i = per_query + per_step[i] if ddpm else cond[i]
            x0_hat = self.denoiser.step(x, cond_i, local).clamp(-1.0, 1.0)
            if ddpm and ts[i] > 1:
                noise = gaussian_noise(seed, n, i + 1).to(patches.device).reshape(B * K, D)
                x = torch.add(x0_hat * c[1], x, alpha=c[2]) + noise * c[3]
            else:
                x = torch.add(x0_hat * c[1], x, alpha=c[2])
        return x0_hat.reshape(B, K, D), attn, z_vl, fmap

    def rank(self, x0: Tensor, attn: Tensor, z_vl: Tensor, fmap: Tensor) -> Tensor:
        """Score [B, K] in [0, 1]. Heuristic (default): (attention at the grasp centre / max attention) x
        (agreement among the K samples). The first factor says the grasp lies in the region the prompt picked
        out; the second is a kernel density over the K samples (the diffusion model's mode), so isolated
        outlier samples rank low. With ``score_head``: the learned P(success) of ``Scorer``, which reads both.
        """
        a, density = self.rank_factors(x0, attn)
        if self.use_scorer:
            return torch.sigmoid(self.scorer(x0, z_vl, fmap, a, density))
        return a * density

    def rank_factors(self, x0: Tensor, attn: Tensor) -> Tuple[Tensor, Tensor]:
        """(attention at each sample's centre / max attention, kernel density among the K samples), [B, K]."""
        B, K = x0.shape[0], x0.shape[1]
        g = self.grid
        amap = attn.reshape(B, 1, g, g)
        amap = amap / amap.flatten(1).max(dim=1)[0].clamp(min=1e-12).reshape(B, 1, 1, 1)
        grid = x0[:, :, :2].unsqueeze(1)  # [B, 1, K, 2] in [-1, 1]
        a = F.grid_sample(amap, grid, mode="bilinear", align_corners=False).reshape(B, K)
        d2 = torch.cdist(x0, x0).pow(2)
        density = torch.exp(-d2 / (2 * self.score_sigma ** 2)).mean(-1)
        return a.clamp(min=0.0), density


@dataclass
class Prediction:
    """Grasps for one query, in the original image's pixels (docs/architecture.md convention)."""

    grasps: np.ndarray  # float32 [K, 6]: x, y, w, h, theta, score (sorted, best first)
    attention: np.ndarray  # float32 [H, W] in [0, 1]: the prompt's guiding region
    timing_ms: dict = field(default_factory=dict)


PROMPT_CACHE_SIZE = 64
"""How many prompt encodings a model keeps (``PromptCache``)."""


class PromptCache:
    """The one prompt cache: prompt -> its encoding, the ``size`` most recently used kept. ``LGD`` and
    ``lgdkit.export.ExportedPredictor`` each hold one (``model.prompt_cache``), so every caller (detect, the
    grasp loop, bench) reuses an encoding without a cache of its own."""

    def __init__(self, size: int = PROMPT_CACHE_SIZE):
        self.size = int(size)
        self._items: dict = {}  # insertion order = use order, most recent last

    def get(self, prompt: str, encode):
        """The encoding of ``prompt``: the cached one, else ``encode(prompt)`` (kept, the least recently used
        one dropped when full)."""
        if prompt in self._items:
            self._items[prompt] = self._items.pop(prompt)
        else:
            if len(self._items) >= self.size:
                self._items.pop(next(iter(self._items)))
            self._items[prompt] = encode(prompt)
        return self._items[prompt]

    def __contains__(self, prompt) -> bool:
        return prompt in self._items

    def __len__(self) -> int:
        return len(self._items)

    def clear(self) -> None:
        self._items.clear()


class NullTokenizer(nn.Module):
    """No-text mode: every prompt is the same single token."""

    def forward(self, text: str) -> Tensor:
        return torch.zeros(1, dtype=torch.int64)


class NullTextEncoder(nn.Module):
    def __init__(self, dim: int = 1):
        super().__init__()
        self.dim = dim

    def forward(self, ids: Tensor, attention_mask: Tensor) -> Tuple[Tensor, Tensor]:
        B, L = ids.shape[0], ids.shape[1]
        return torch.zeros(B, L, self.dim), torch.zeros(B, self.dim)


def check_outputs(grasps, attention, samples: int, hw: tuple, source: str) -> tuple[np.ndarray, np.ndarray]:
    """A model's raw prediction as float32 arrays, checked: grasps [samples, 6] and attention [H, W], every
    value finite. ModelFileError naming ``source`` otherwise (a broken checkpoint or export must not hand
    NaN grasps, or grasps of another layout, to a robot)."""
    from lgdkit.errors import ModelFileError

    g = np.asarray(grasps.detach().cpu() if isinstance(grasps, Tensor) else grasps, dtype=np.float32)
    a = np.asarray(attention.detach().cpu() if isinstance(attention, Tensor) else attention, dtype=np.float32)
    if g.shape != (samples, 6):
        raise ModelFileError(f"{source} returned grasps of shape {list(g.shape)}, expected [{samples}, 6].")
    if a.shape != tuple(hw):
        raise ModelFileError(f"{source} returned an attention map of shape {list(a.shape)}, expected "
                             f"{list(hw)}.")
    if not (np.isfinite(g).all() and np.isfinite(a).all()):
        raise ModelFileError(f"{source} returned NaN or infinite values: the model file is broken.")
    return g, a


def original_pixels(grasps: Tensor, scale: float, pad_x: float, pad_y: float, H: int, W: int) -> Tensor:
    """Model-input pixel grasps [..., 5+] -> original-image pixels (θ unchanged by a letterbox); ``scale``,
    ``pad_x``, ``pad_y`` are the letterbox's (``lgdkit.model.letterbox.letterbox``).

    A centre the sampler put on the grey padding is moved onto the image's nearest edge pixel, so every
    grasp's centre lies inside the H x W image (on a 20000 x 20 image the picture is one model pixel high
    and nearly every centre would otherwise land thousands of pixels off it). Shared by ``LGDCore`` and the
    AOTInductor export's Python side (``lgdkit.export_pt2``)."""
    out = grasps.clone()
    out[..., 0] = ((grasps[..., 0] - pad_x) / scale).clamp(0.0, float(W - 1))
    out[..., 1] = ((grasps[..., 1] - pad_y) / scale).clamp(0.0, float(H - 1))
    out[..., 2] = grasps[..., 2] / scale
    out[..., 3] = grasps[..., 3] / scale
    return out


def attention_map(attn: Tensor, grid: int, S: int, H: int, W: int) -> Tensor:
    """Patch attention [N = grid²] of an S x S letterboxed input -> [H, W] over the original image, scaled to
    [0, 1]."""
    a = attn.reshape(1, 1, grid, grid)
    a = F.interpolate(a, size=[S, S], mode="bilinear", align_corners=False)
    _, nh, nw, px, py = letterbox_fit(H, W, S)
    a = a[:, :, py:py + nh, px:px + nw]
    a = F.interpolate(a, size=[H, W], mode="bilinear", align_corners=False)[0, 0]
    return a / a.max().clamp(min=1e-12)


class LGDCore(nn.Module):
    """The scriptable inference path: pre-processing, encoders, fusion, sampler, ranking, post-processing."""

    def __init__(self, cfg: LGDConfig, vision: nn.Module, tokenizer: nn.Module, text_encoder: nn.Module,
                 text_dim: int):
        super().__init__()
        self.S = cfg.image_size
        self.vision = vision
        self.tokenizer = tokenizer
        self.text_encoder = text_encoder
        if cfg.head == "grconvnet":
            from lgdkit.model.baselines import GRConvHead

            self.head = GRConvHead(cfg, int(vision.out_channels), text_dim, int(vision.stride))
        else:
            self.head = LGDHead(cfg, int(vision.out_channels), text_dim, int(vision.stride))
        self.codec = GraspCodec(cfg.image_size, cfg.size_max_frac)

    @torch.jit.ignore
    def codec_device(self) -> torch.device:
        return next(self.head.parameters()).device

    # ---- pre/post-processing (the single source of truth for train, predict and export) ----
    def letterbox(self, image: Tensor) -> Tuple[Tensor, float, float, float]:
        """uint8 [H, W, 3] of any size -> uint8 [1, 3, S, S] (``lgdkit.model.letterbox``), scale, pads."""
        return letterbox(image, self.S)

    def to_original(self, grasps: Tensor, scale: float, pad_x: float, pad_y: float, H: int, W: int) -> Tensor:
        """Model-input pixel grasps [..., 5+] -> original-image pixels (:func:`original_pixels`)."""
        return original_pixels(grasps, scale, pad_x, pad_y, H, W)

    def attention_image(self, attn: Tensor, H: int, W: int) -> Tensor:
        """Patch attention [N] -> [H, W] over the original image, scaled to [0, 1] (:func:`attention_map`)."""
        return attention_map(attn, self.head.grid, self.S, H, W)

    # ---- encoders ----
    @torch.jit.export
    def encode_image(self, images: Tensor) -> Tensor:
        """uint8 [B, 3, S, S] -> patch features [B, C, gh, gw]."""
        return self.vision(self.vision.preprocess(images))

    @torch.jit.export
    def encode_prompt(self, prompt: str) -> Tuple[Tensor, Tensor]:
        """One prompt -> token states [1, L, Dt], mask [1, L]."""
        ids = self.tokenizer(prompt).unsqueeze(0)
        mask = torch.ones_like(ids, dtype=torch.bool)
        tokens, _ = self.text_encoder(ids, mask)
        return tokens, mask

    # ---- sampling ----
    @torch.jit.export
    def sample(self, patches: Tensor, tokens: Tensor, mask: Tensor, seed: int, steps: int, samples: int,
               ddpm: bool) -> Tuple[Tensor, Tensor, Tensor]:
        """-> grasp vectors [B, K, 6], scores [B, K], attention [B, N] (whatever the head)."""
        return self.head.generate(patches, tokens, mask, seed, steps, samples, ddpm)

    def decode(self, x0: Tensor, scores: Tensor) -> Tensor:
        """[..., K, 6] vectors + [..., K] scores -> [..., K, 6] model-pixel grasps (x, y, w, h, θ, score), best
        first along K; equal scores keep their sample order (so the first is ``scores.argmax(-1)``'s). The one
        decode-and-rank of predict, export and evaluation."""
        out = torch.cat([self.codec.decode(x0), scores.unsqueeze(-1)], dim=-1)
        order = torch.sort(scores, dim=-1, descending=True, stable=True)[1]
        return torch.gather(out, -2, order.unsqueeze(-1).expand(out.shape))

    @torch.jit.export
    def infer_tokens(self, image: Tensor, tokens: Tensor, mask: Tensor, seed: int, steps: int, samples: int,
                     ddpm: bool) -> Tuple[Tensor, Tensor]:
        """uint8 [H, W, 3] + encoded prompt -> grasps [K, 6] in original pixels, attention [H, W]."""
        H, W = int(image.shape[0]), int(image.shape[1])
        img, scale, pad_x, pad_y = self.letterbox(image)
        patches = self.encode_image(img)
        x0, scores, attn = self.sample(patches, tokens, mask, seed, steps, samples, ddpm)
        grasps = self.to_original(self.decode(x0[0], scores[0]), scale, pad_x, pad_y, H, W)
        return grasps, self.attention_image(attn[0], H, W)

    @torch.jit.export
    def infer(self, image: Tensor, prompt: str, seed: int, steps: int, samples: int,
              ddpm: bool) -> Tuple[Tensor, Tensor]:
        tokens, mask = self.encode_prompt(prompt)
        return self.infer_tokens(image, tokens, mask, seed, steps, samples, ddpm)


def check_prompt_window(tokenizer, prompt: str) -> None:
    """InputError for a prompt ``tokenizer`` reads no word piece from (only control or zero-width
    characters); a warning (logging) when it has more word pieces than the text encoder's window
    (``max_len - 2``), which then sees only the first ones. Nothing for a tokenizer without word pieces."""
    if not (hasattr(tokenizer, "wordpiece_ids") and hasattr(tokenizer, "max_len")):
        return
    keep = int(tokenizer.max_len) - 2
    n = len(tokenizer.wordpiece_ids(prompt, keep + 1))
    if n == 0:
        from lgdkit.errors import InputError

        raise InputError(f"the prompt {prompt!r} holds no word the text encoder can read (only spaces, "
                         "control or zero-width characters).")
    if n > keep:
        log.warning("the prompt is longer than the text encoder's window of %d word pieces: it reads "
                    "only %r...", keep, _window_text(tokenizer, prompt, keep))


def _window_text(tokenizer, prompt: str, keep: int) -> str:
    """The words of ``prompt`` the text encoder reads (its first ``keep`` word pieces), for the warning."""
    words = prompt.split()
    for k in range(len(words), 0, -1):
        if len(tokenizer.wordpiece_ids(" ".join(words[:k]), keep + 1)) <= keep:
            return " ".join(words[:k])
    return ""


def build_encoders(cfg: LGDConfig, text_weights: Optional[str] = None):
    """-> (vision, tokenizer, text_encoder, text_dim) for a config (pretrained weights from packages)."""
    from lgdkit.model.vision import make_vision_encoder

    vision = make_vision_encoder(cfg.vision, pretrained=cfg.vision_pretrained, weights_path=cfg.vision_weights,
                                 freeze=cfg.vision_freeze, multi_scale=cfg.vision_multi_scale,
                                 fine=cfg.vision_fine)
    if cfg.text == "none":
        return vision, NullTokenizer(), NullTextEncoder(1), 1
    if cfg.text != "minilm":
        from lgdkit.errors import ModelFileError

        raise ModelFileError(f"unknown text encoder '{cfg.text}' in config (known: minilm, none).")
    from lgdkit.model.text import TextEncoder

    te = TextEncoder.from_pretrained(text_weights, max_len=cfg.text_max_len, freeze=True)
    return vision, te.tokenizer, te.encoder, int(te.hidden_size)


class LGD(nn.Module):
    """Language-driven grasp detection (the paper's method). See the module docstring."""

    def __init__(self, cfg: LGDConfig, text_weights: Optional[str] = None):
        super().__init__()
        self.cfg = cfg
        vision, tok, enc, text_dim = build_encoders(cfg, text_weights)
        self.core = LGDCore(cfg, vision, tok, enc, text_dim)
        self.prompt_cache = PromptCache()  # per prompt: token states [L, Dt] on the CPU
        self.stage = "all"  # what forward() trains: all (the model's losses) | scorer (``score_loss``)

    # -- which parameters are trained / saved --
    def frozen_prefixes(self) -> List[str]:
        """State-dict prefixes that come from pretrained packages and are not trained (not saved)."""
        out = ["core.text_encoder."]
        c = self.cfg
        if c.vision_freeze == "all" and c.vision_pretrained and c.vision_weights is None and c.vision != "tiny":
            out.append("core.vision.")  # rebuilt from the installed weight package
        return out

    def train(self, mode: bool = True):
        super().train(mode)
        # Frozen encoders stay in eval mode (BatchNorm statistics, dropout) whatever the head does.
        self.core.text_encoder.eval()
        if self.cfg.vision_freeze == "all":
            self.core.vision.eval()
        return self

    @property
    def device(self) -> torch.device:
        return self.core.codec_device()

    # -- encoders with caching (python side) --
    @torch.no_grad()
    def encode_prompts(self, prompts: List[str]) -> Tuple[Tensor, Tensor]:
        """Prompts -> padded token states [B, L, Dt] and mask [B, L]; each unique prompt is encoded once (and
        kept in ``prompt_cache``)."""
        encoded = {p: self.prompt_cache.get(p, lambda q: self.core.encode_prompt(q)[0][0].cpu())
                   for p in dict.fromkeys(prompts)}
        seqs = [encoded[p] for p in prompts]
        L = max(s.shape[0] for s in seqs)
        tokens = torch.zeros(len(seqs), L, seqs[0].shape[-1])
        mask = torch.zeros(len(seqs), L, dtype=torch.bool)
        for i, s in enumerate(seqs):
            tokens[i, : s.shape[0]] = s
            mask[i, : s.shape[0]] = True
        return tokens.to(self.device), mask.to(self.device)

    def image_features(self, images: Tensor) -> Tensor:
        """uint8 [B, 3, S, S] -> [B, C, gh, gw]; no gradient through a frozen backbone."""
        if self.cfg.vision_freeze == "all":
            with torch.no_grad():
                return self.core.encode_image(images)
        return self.core.encode_image(images)

    def image_prefix(self, images: Tensor) -> Tensor:
        """uint8 [B, 3, S, S] -> the output of the backbone's ``prefix`` (the part ``vision_freeze=partial``
        keeps frozen), no gradient: what ``lgdkit.prepare`` caches for a partially frozen backbone."""
        vision = self.core.vision
        with torch.no_grad():
            return vision.prefix(vision.preprocess(images))

    def batch_features(self, batch: dict) -> Tensor:
        """A batch's image features ``[B, C, gh, gw]`` from whichever it holds: ``patches`` (cached features of
        a frozen backbone), ``prefix`` (the cached frozen prefix of a partially frozen one: the trained rest of
        the backbone runs here, with gradients) or ``image`` (uint8 [B, 3, S, S])."""
        dev = self.device
        if "patches" in batch:
            return batch["patches"].to(dev).float()
        if "prefix" in batch:
            return self.core.vision.suffix(batch["prefix"].to(dev).float())
        return self.image_features(batch["image"].to(dev))

    def forward(self, batch: dict) -> Tuple[Tensor, dict]:
        """= ``training_loss``, or ``score_loss`` when ``self.stage == "scorer"`` (so that
        DistributedDataParallel can wrap the model)."""
        if self.stage == "scorer":
            return self.score_loss(batch)
        return self.training_loss(batch)

    def _inputs(self, batch: dict) -> Tuple[Tensor, Tensor, Tensor]:
        dev = self.device
        patches = self.batch_features(batch)
        if "text_tokens" in batch:
            tokens, mask = batch["text_tokens"].to(dev).float(), batch["text_mask"].to(dev)
        else:
            tokens, mask = self.encode_prompts(list(batch["prompt"]))
        return patches, tokens, mask

    def score_loss(self, batch: dict) -> Tuple[Tensor, dict]:
        """The learned ranking's loss: the frozen model draws K = ``cfg.samples`` grasps per query with its own
        sampler (DDIM, ``cfg.steps``; noise seed ``batch["seed"]``), each is labelled with the paper's success
        test against the query's ground truth (``batch["gt_all"]``: every GT grasp per sample, model-input
        pixels; else ``grasps``/``grasp_mask``), and ``Scorer`` learns P(success) by binary cross-entropy.
        Logs the top-1 success the learned and the heuristic ranking would give on these draws."""
        from lgdkit.geometry import success_any

        cfg, head = self.cfg, self.core.head
        patches, tokens, mask = self._inputs(batch)
        with torch.no_grad():
            x0, attn, z_vl, fmap = head.denoise(patches, tokens, mask, int(batch.get("seed", 0)), cfg.steps,
                                                cfg.samples, False)
            a, density = head.rank_factors(x0, attn)
            g = self.core.codec.decode(x0).cpu().numpy()
        if "gt_all" in batch:
            gts = list(batch["gt_all"])
        else:
            gm = batch["grasp_mask"].bool()
            gts = [batch["grasps"][i][gm[i]].numpy() for i in range(len(gm))]
        labels = np.zeros(g.shape[:2], dtype=np.float32)
        for i, gt in enumerate(gts):
            if len(gt):
                labels[i] = success_any(g[i], gt)
        y = torch.from_numpy(labels).to(x0.device)
        logits = head.scorer(x0, z_vl, fmap, a, density)
        loss = F.binary_cross_entropy_with_logits(logits, y)
        rows = torch.arange(len(y), device=y.device)
        logs = {"loss": float(loss.detach()), "l_score": float(loss.detach()), "positive_rate": float(y.mean()),
                "top1_learned": float(y[rows, logits.argmax(1)].mean()),
                "top1_heuristic": float(y[rows, (a * density).argmax(1)].mean()),
                "any_of_k": float(y.max(1)[0].mean())}
        return loss, logs

    # -- the training contract --
    def training_loss(self, batch: dict) -> Tuple[Tensor, dict]:
        """batch: ``grasps`` float [B, G, 5] (model-input pixels), ``grasp_mask`` bool [B, G], and either
        ``patches`` [B, C, gh, gw] (cached features), ``prefix`` (``batch_features``) or ``image`` uint8
        [B, 3, S, S], and either
        ``text_tokens`` [B, L, Dt] + ``text_mask`` [B, L] or ``prompt`` list[str].

        L = L_diffusion (MSE on x0) + λ·L_contrastive (the paper's hinge, at t = T or at the sampled t), plus
        lgdkit's optional λ_att·L_attention (``LGDHead.attention_loss``; 0 in the paper preset).
        ``diffusion_repeats`` draws of (GT grasp, t, ε) per sample share one fusion pass.
        """
        cfg = self.cfg
        dev = self.device
        patches, tokens, mask = self._inputs(batch)
        gmask = batch["grasp_mask"].to(dev).bool()
        grasps = batch["grasps"].to(dev).float()
        return self.core.head.training_loss(patches, tokens, mask, grasps, gmask, self.core.codec, cfg)

    # -- the inference contract --
    @torch.no_grad()
    def predict(self, image, prompt: str, samples: Optional[int] = None, steps: Optional[int] = None,
                seed: Optional[int] = 0, top_k: Optional[int] = None, sampler: Optional[str] = None,
                prompt_cache: Optional[Tuple[Tensor, Tensor]] = None) -> Prediction:
        """image: uint8 [H, W, 3] RGB (numpy or tensor), any size; prompt: the instruction.

        Returns grasps [K, 6] (x, y, w, h, θ, score) in the original image's pixels, best first.
        ``seed`` fixes the sampler noise (None: a random seed); ``prompt_cache`` from :meth:`encode_prompt`.
        """
        from lgdkit.model.config import check_sampling

        self.eval()
        cfg = self.cfg
        samples, steps, sampler = check_sampling(cfg, samples, steps, sampler)
        t0 = time.perf_counter()
        img = torch.as_tensor(np.ascontiguousarray(image)).to(self.device)
        if prompt_cache is None:
            prompt_cache = self.encode_prompt(prompt)
        t1 = time.perf_counter()
        if seed is None:
            seed = int(torch.randint(0, 2**31 - 1, (1,)))
        ddpm = sampler == "ddpm"
        grasps, attn = self.core.infer_tokens(img, prompt_cache[0], prompt_cache[1], int(seed), steps, samples,
                                              ddpm)
        t2 = time.perf_counter()
        g, attn = check_outputs(grasps, attn, samples, tuple(img.shape[:2]), getattr(self, "model_dir", "the model"))
        if top_k is not None:
            g = g[:top_k]
        return Prediction(g, attn,
                          {"text": (t1 - t0) * 1e3, "image_and_sampling": (t2 - t1) * 1e3, "total": (t2 - t0) * 1e3})

    @torch.no_grad()
    def encode_prompt(self, prompt: str) -> Tuple[Tensor, Tensor]:
        """A prompt's encoding, reusable across frames of a stream (``predict(..., prompt_cache=...)``).

        InputError for a prompt the tokenizer reads no word piece from (only control or zero-width
        characters); a warning (logging) when it has more word pieces than the text encoder's window
        (``text_max_len``), which then sees only the first ones."""
        check_prompt_window(self.core.tokenizer, prompt)
        tokens, mask = self.encode_prompts([prompt])
        return tokens, mask
