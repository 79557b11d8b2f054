"""Gaussian diffusion over grasp vectors: cosine schedule, x0-prediction, DDPM and DDIM samplers.

Everything here is TorchScript-friendly: the schedule lives in buffers, samplers are plain loops over
tensors, and noise comes from :func:`gaussian_noise`, a counter-based generator written in tensor ops, so that
eager, TorchScript and C++ runs draw bit-identical noise for the same seed.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def cosine_alpha_bar(T: int, s: float = 0.008) -> torch.Tensor:
    """ᾱ_t for t = 1..T (index t-1) of Nichol & Dhariwal's cosine schedule, shape [T], float64->float32."""
    steps = torch.arange(T + 1, dtype=torch.float64)
    f = torch.cos(((steps / T) + s) / (1 + s) * math.pi / 2) ** 2
    alpha_bar = f / f[0]
    betas = (1 - alpha_bar[1:] / alpha_bar[:-1]).clamp(max=0.999)
    return torch.cumprod(1 - betas, dim=0).float()


def _mix(x: torch.Tensor) -> torch.Tensor:
    # An integer hash kept below 2**31 so that int64 products never overflow (same result everywhere).
    m = 0x7FFFFFFF
    x = ((x ^ (x >> 16)) * 0x45D9F3B) & m
    x = ((x ^ (x >> 16)) * 0x45D9F3B) & m
    x = (x ^ (x >> 16)) & m
    return x


def gaussian_noise(seed: int, n: int, offset: int = 0) -> torch.Tensor:
    """``n`` standard-normal floats [n] for ``seed``; ``offset`` selects a disjoint stream (e.g. per step).

    Box-Muller over two hashed uniforms per value. Deterministic across eager / TorchScript / libtorch.
    """
    idx = torch.arange(n, dtype=torch.int64) + offset * 1000003
    base = (seed * 2654435 + 12345) & 0x7FFFFFFF
    a = _mix(_mix(idx * 2 + base) + 7)
    b = _mix(_mix(idx * 2 + 1 + base) + 13)
    u1 = (a.double() + 0.5) / 2147483648.0
    u2 = (b.double() + 0.5) / 2147483648.0
    z = torch.sqrt(-2.0 * torch.log(u1)) * torch.cos(2.0 * math.pi * u2)
    return z.float()


class GaussianDiffusion(nn.Module):
    """The forward process q(x_t | x_0) and the reverse samplers, for x0-predicting denoisers.

    Timesteps are integers t in [1, T]; ``alpha_bar[t - 1]`` is ᾱ_t. Vectors are [B, D] in [-1, 1].
    """

    def __init__(self, T: int = 1000, clip: bool = True):
        super().__init__()
        self.T = T
        self.clip = clip
        self.register_buffer("alpha_bar", cosine_alpha_bar(T), persistent=False)
        # the same values as plain floats, for the samplers' constants (no tensor work, nothing data-dependent
        # for torch.export to guard on)
        self.alpha_bar_values: list[float] = self.alpha_bar.tolist()

    def ab(self, t: torch.Tensor) -> torch.Tensor:
        """ᾱ_t for integer timesteps t [B] (1..T) -> [B, 1]."""
        return self.alpha_bar[t - 1].unsqueeze(-1)

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        ab = self.ab(t)
        return ab.sqrt() * x0 + (1 - ab).sqrt() * noise

    def ddim_timesteps(self, steps: int) -> list[int]:
        """``steps`` timesteps from T down to 1, evenly spaced (``steps == T`` gives every step)."""
        steps = max(1, min(steps, self.T))
        out: list[int] = []
        for i in range(steps):
            # explicit floats: a frozen graph constant-folds the int operands otherwise and then fails on round()
            t = int(round(float(self.T) - float(i) * float(self.T - 1) / float(max(steps - 1, 1)))) \
                if steps > 1 else self.T
            out.append(max(1, min(self.T, t)))
        return out

    def ab_at(self, t: int) -> torch.Tensor:
        """ᾱ_t as a 0-d tensor, with ᾱ_0 = 1."""
        if t <= 0:
            return torch.ones((), dtype=self.alpha_bar.dtype, device=self.alpha_bar.device)
        return self.alpha_bar[t - 1]

    def coefficients(self, ts: list[int], ddpm: bool) -> list[list[float]]:
        """The samplers' per-step constants [len(ts), 4] for timesteps ``ts`` (T down to 1): 1 / max(sqrt(ᾱ_t),
        1e-4) (the local-feature rescaling), then (c0, ct, σ) with x_prev = c0·x̂0 + ct·x_t + σ·noise, which is
        :meth:`ddim_step` (σ = 0, the next of ``ts`` as t_prev) or :meth:`ddpm_step` rearranged."""
        rows: list[list[float]] = []
        ab = self.alpha_bar_values
        for i in range(len(ts)):
            t = ts[i]
            ab_t = ab[t - 1]
            t_prev = t - 1 if ddpm else (ts[i + 1] if i + 1 < len(ts) else 0)
            ab_prev = ab[t_prev - 1] if t_prev > 0 else 1.0
            inv = 1.0 / max(math.sqrt(ab_t), 1e-4)
            if ddpm:
                beta_t = 1 - ab_t / ab_prev
                c0 = math.sqrt(ab_prev) * beta_t / (1 - ab_t)
                ct = math.sqrt(1 - beta_t) * (1 - ab_prev) / (1 - ab_t)
                sigma = math.sqrt(beta_t * (1 - ab_prev) / (1 - ab_t)) if t > 1 else 0.0
                rows.append([inv, c0, ct, sigma])
            else:
                # eps = (x_t - sqrt(ᾱ_t) x̂0) / sqrt(1 - ᾱ_t); x_prev = sqrt(ᾱ_prev) x̂0 + sqrt(1 - ᾱ_prev) eps
                r = math.sqrt(1 - ab_prev) / math.sqrt(max(1 - ab_t, 1e-12))
                rows.append([inv, math.sqrt(ab_prev) - r * math.sqrt(ab_t), r, 0.0])
        return rows

    def ddim_step(self, x_t: torch.Tensor, x0_hat: torch.Tensor, t: int, t_prev: int) -> torch.Tensor:
        """Deterministic DDIM (eta = 0) from t to t_prev (< t; 0 = the end) given the predicted x0."""
        ab_t = self.ab_at(t)
        ab_prev = self.ab_at(t_prev)
        eps = (x_t - ab_t.sqrt() * x0_hat) / (1 - ab_t).clamp(min=1e-12).sqrt()
        return ab_prev.sqrt() * x0_hat + (1 - ab_prev).sqrt() * eps

    def ddpm_step(self, x_t: torch.Tensor, x0_hat: torch.Tensor, t: int, noise: torch.Tensor) -> torch.Tensor:
        """Ancestral step t -> t-1 with the fixed-small posterior variance (no noise at t = 1)."""
        ab_t = self.ab_at(t)
        ab_prev = self.ab_at(t - 1)
        beta_t = 1 - ab_t / ab_prev
        c0 = ab_prev.sqrt() * beta_t / (1 - ab_t)
        ct = (1 - beta_t).sqrt() * (1 - ab_prev) / (1 - ab_t)
        mean = c0 * x0_hat + ct * x_t
        if t <= 1:
            return mean
        var = beta_t * (1 - ab_prev) / (1 - ab_t)
        return mean + var.sqrt() * noise


def contrastive_loss(x0_tilde: torch.Tensor, x_t: torch.Tensor, alpha_bar_t: torch.Tensor) -> torch.Tensor:
    """The paper's L_contrastive = max(0, ||(sqrt(ᾱ) x̃0 - x_t) / sqrt(1 - ᾱ)||² - M), per sample [B].

    ``x0_tilde`` and ``x_t`` are [B, M]; ``alpha_bar_t`` is [B, 1] (ᾱ at the timestep it is evaluated at).
    """
    M = x0_tilde.shape[-1]
    u = (alpha_bar_t.sqrt() * x0_tilde - x_t) / (1 - alpha_bar_t).clamp(min=1e-8).sqrt()
    return torch.relu(u.pow(2).sum(-1) - M)


def contrastive_unhinged(x0_tilde: torch.Tensor, x_t: torch.Tensor, alpha_bar_t: torch.Tensor) -> torch.Tensor:
    """||(sqrt(ᾱ) x̃0 - x_t) / sqrt(1 - ᾱ)||² - M without the hinge (Proposition 1's quantity), [B]."""
    M = x0_tilde.shape[-1]
    u = (alpha_bar_t.sqrt() * x0_tilde - x_t) / (1 - alpha_bar_t).clamp(min=1e-8).sqrt()
    return u.pow(2).sum(-1) - M
