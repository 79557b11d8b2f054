"""GR-ConvNet + text: the field's usual per-pixel baseline, selected by ``LGDConfig.head = "grconvnet"``.

A GR-ConvNet-style decoder (residual blocks + transposed convolutions) over the same backbone features as
LGD, with the prompt's sentence embedding fused at the bottleneck (FiLM: per-channel scale and shift), predicts
four maps at stride 4: grasp quality, cos 2θ, sin 2θ and opening width. Training follows GR-ConvNet (smooth
L1 on all maps; quality = 1 on the central third of each ground-truth rectangle, angle and width there); the
encoder is not detached, so it trains end to end wherever the backbone is not frozen. Decoding takes the top-K
peaks of the (3×3 max-pooled) quality map; the top-1 peak is the grasp the metric scores. The jaw size h of a
peak is w/2, as in GR-ConvNet's evaluation. It shares ``generate``/``training_loss`` with ``LGDHead`` so
training, evaluation and export treat both heads alike.
"""

from __future__ import annotations

from typing import Tuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class _Res(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.c1 = nn.Conv2d(c, c, 3, padding=1)
        self.b1 = nn.BatchNorm2d(c)
        self.c2 = nn.Conv2d(c, c, 3, padding=1)
        self.b2 = nn.BatchNorm2d(c)

    def forward(self, x: Tensor) -> Tensor:
        return x + self.b2(self.c2(F.relu(self.b1(self.c1(x)))))


class GRConvHead(nn.Module):
    def __init__(self, cfg, vision_channels: int, text_dim: int, vision_stride: int):
        super().__init__()
        self.grid = cfg.image_size // vision_stride  # the side of the vision encoder's patch grid
        self.S = cfg.image_size
        self.size_max = cfg.image_size * cfg.size_max_frac
        self.use_text = cfg.text != "none"
        c = 128
        self.inp = nn.Sequential(nn.Conv2d(vision_channels, c, 1), nn.BatchNorm2d(c), nn.ReLU())
        self.film = nn.Linear(text_dim, 2 * c)
        self.res = nn.Sequential(*[_Res(c) for _ in range(3)])
        self.up = nn.Sequential(
            nn.ConvTranspose2d(c, 64, 4, stride=2, padding=1), nn.BatchNorm2d(64), nn.ReLU(),
            nn.ConvTranspose2d(64, 32, 4, stride=2, padding=1), nn.BatchNorm2d(32), nn.ReLU())
        self.maps = nn.Conv2d(32, 4, 3, padding=1)

    def forward_maps(self, patches: Tensor, tokens: Tensor, mask: Tensor) -> Tensor:
        """-> [B, 4, 4·gh, 4·gw]: quality (sigmoid), cos 2θ, sin 2θ (tanh), width / size_max (sigmoid)."""
        h = self.inp(patches)
        if self.use_text:
            m = mask.to(tokens.dtype).unsqueeze(-1)
            pooled = (tokens * m).sum(1) / m.sum(1).clamp(min=1.0)
            pooled = F.normalize(pooled, dim=-1)
            gb = self.film(pooled)
            gamma, beta = gb.chunk(2, dim=-1)
            h = h * (1 + gamma[:, :, None, None]) + beta[:, :, None, None]
        h = self.up(self.res(h))
        o = self.maps(h)
        return torch.cat([torch.sigmoid(o[:, :1]), torch.tanh(o[:, 1:3]), torch.sigmoid(o[:, 3:])], dim=1)

    def generate(self, patches: Tensor, tokens: Tensor, mask: Tensor, seed: int, steps: int, samples: int,
                 ddpm: bool) -> Tuple[Tensor, Tensor, Tensor]:
        maps = self.forward_maps(patches, tokens, mask)
        B, _, H, W = maps.shape
        q = maps[:, 0]
        peak = q * (F.max_pool2d(q.unsqueeze(1), 3, 1, 1).squeeze(1) == q).to(q.dtype)
        K = min(samples, H * W)
        scores, idx = peak.flatten(1).topk(K, dim=1)
        ys = torch.div(idx, W, rounding_mode="floor")
        xs = idx - ys * W
        flat = maps.flatten(2)  # [B, 4, H*W]
        gi = idx.unsqueeze(1).expand(B, 4, K)
        v = torch.gather(flat, 2, gi)  # [B, 4, K]
        cos2, sin2, width = v[:, 1], v[:, 2], v[:, 3]
        norm = torch.sqrt(cos2 * cos2 + sin2 * sin2).clamp(min=1e-6)
        x = (xs.to(q.dtype) + 0.5) / W * 2 - 1
        y = (ys.to(q.dtype) + 0.5) / H * 2 - 1
        w = width * 2 - 1
        h = width * 0.5 * 2 - 1
        x0 = torch.stack([x, y, w, h, cos2 / norm, sin2 / norm], dim=-1)
        attn = F.adaptive_avg_pool2d(q.unsqueeze(1), [self.grid, self.grid]).flatten(1)
        attn = attn / attn.sum(1, keepdim=True).clamp(min=1e-12)
        return x0, scores, attn

    @torch.jit.unused
    def targets(self, grasps: Tensor, gmask: Tensor, H: int, W: int) -> Tensor:
        """GR-ConvNet training maps [B, 4, H, W] from GT grasps [B, G, 5] (model-input pixels)."""
        B, G = grasps.shape[:2]
        ys = (torch.arange(H, dtype=torch.float32, device=grasps.device) + 0.5) * (self.S / H)
        xs = (torch.arange(W, dtype=torch.float32, device=grasps.device) + 0.5) * (self.S / W)
        yy, xx = torch.meshgrid(ys, xs, indexing="ij")
        g = grasps[:, :, :, None, None]
        dx, dy = xx - g[:, :, 0], yy - g[:, :, 1]
        th = g[:, :, 4]
        u = dx * torch.cos(th) - dy * torch.sin(th)  # along the opening axis (cos θ, -sin θ)
        n = dx * torch.sin(th) + dy * torch.cos(th)
        inside = (u.abs() <= g[:, :, 2] / 6) & (n.abs() <= g[:, :, 3] / 2) & gmask[:, :, None, None]
        any_in = inside.any(1)
        first = inside.float().argmax(1)  # the first covering grasp
        sel = torch.gather(grasps, 1, first.flatten(1).unsqueeze(-1).expand(B, H * W, 5)).reshape(B, H, W, 5)
        f = any_in.float()
        return torch.stack([f, torch.cos(2 * sel[..., 4]) * f, torch.sin(2 * sel[..., 4]) * f,
                            (sel[..., 2] / self.size_max).clamp(0, 1) * f], dim=1)

    @torch.jit.unused
    def training_loss(self, patches: Tensor, tokens: Tensor, mask: Tensor, grasps: Tensor, gmask: Tensor,
                      codec, cfg) -> Tuple[Tensor, dict]:
        maps = self.forward_maps(patches, tokens, mask)
        tgt = self.targets(grasps, gmask, maps.shape[2], maps.shape[3])
        per = [F.smooth_l1_loss(maps[:, i], tgt[:, i]) for i in range(4)]
        loss = sum(per)
        names = ["l_quality", "l_cos", "l_sin", "l_width"]
        logs = {k: float(v.detach()) for k, v in zip(names, per)}
        logs["loss"] = float(loss.detach())
        return loss, logs


