"""``LGDConfig``: every size, the schedule, normalisation and grasp parameterisation of an LGD model.

Saved as ``config.json`` inside every checkpoint and export; ``LGDConfig.from_dict`` rebuilds it, so loading
a model needs no flags. Presets: ``tiny`` (tests), ``cpu`` (the embedded default model, trainable on two CPU
cores in about an hour), ``paper`` (the paper's sizes: ResNet-50, 6 fusion layers).

Grasp parameterisation (the paper's M = 5 parameters x, y, w, h, θ, made continuous): the model's grasp
vector has ``GRASP_DIM = 6`` entries, all in [-1, 1] on the letterboxed ``image_size`` square:
``(2x/S - 1, 2y/S - 1, 2w/(S·size_max_frac) - 1, 2h/(S·size_max_frac) - 1, cos 2θ, sin 2θ)``. The angle is
encoded by (cos 2θ, sin 2θ) because a rectangle is the same under θ ≡ θ + π; M in the contrastive hinge is 6.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from dataclasses import dataclass, field

GRASP_DIM = 6
SAMPLERS = ("ddim", "ddpm")
MAX_SAMPLES = 1024
"""Most grasp samples K per query (the K samples run as one batch; memory grows linearly with K)."""


class Range(typing.NamedTuple):
    """Allowed values of a numeric config field: ``lo <= v <= hi`` (``lo < v`` with ``lo_open``), optionally a
    multiple of ``step``."""

    lo: float
    hi: float
    lo_open: bool = False
    step: int = 1

    def describe(self) -> str:
        lo = f"> {self.lo:g}" if self.lo_open else f">= {self.lo:g}"
        return f"{lo} and <= {self.hi:g}" + (f", a multiple of {self.step}" if self.step > 1 else "")

    def holds(self, v) -> bool:
        above = v > self.lo if self.lo_open else v >= self.lo
        return above and v <= self.hi and (self.step == 1 or v % self.step == 0)


LIMITS: dict[str, Range] = {
    "image_size": Range(32, 1024, step=32), "size_max_frac": Range(0.0, 1.0, lo_open=True),
    "text_max_len": Range(2, 512), "d_model": Range(8, 4096), "n_heads": Range(1, 64),
    "image_layers": Range(0, 24), "fusion_layers": Range(0, 24), "d_vl": Range(1, 8192),
    "dropout": Range(0.0, 0.9), "d_ts": Range(2, 4096, step=2), "d_vlp": Range(1, 4096), "d_df": Range(1, 4096),
    "denoiser_hidden": Range(1, 8192), "denoiser_layers": Range(1, 16), "T": Range(1, 10_000),
    "steps": Range(1, 10_000), "samples": Range(1, MAX_SAMPLES), "score_sigma": Range(0.0, 10.0, lo_open=True),
    "score_hidden": Range(1, 4096), "lambda_contrastive": Range(0.0, 1e6), "lambda_attention": Range(0.0, 1e6),
    "lambda_align": Range(0.0, 1e6), "align_tau": Range(0.0, 10.0, lo_open=True), "diffusion_repeats": Range(1, 64),
}
"""The range of every numeric LGDConfig field (``LGDConfig.__post_init__`` checks them all)."""
CHOICES: dict[str, tuple] = {
    "vision": ("efficientnet_lite0", "resnet50", "tiny"), "vision_freeze": ("all", "partial", "none"),
    "text": ("minilm", "none"), "head": ("lgd", "grconvnet"), "sampler": SAMPLERS,
    "contrastive_t": ("T", "sampled", "late"),
}
"""The allowed values of every LGDConfig field that names a variant."""


def _kind(v) -> str:
    return "true/false" if isinstance(v, bool) else type(v).__name__


def _field_problem(name: str, hint, v) -> str | None:
    """Why value ``v`` does not fit field ``name`` of type ``hint`` (and its LIMITS / CHOICES), or None."""
    if hint is int:
        if not isinstance(v, int) or isinstance(v, bool):
            return f"'{name}' must be an integer, not {v!r} ({_kind(v)})"
    elif hint is float:
        if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
            return f"'{name}' must be a finite number, not {v!r}"
    elif hint is bool:
        if not isinstance(v, bool):
            return f"'{name}' must be true or false, not {v!r}"
    elif hint is str:
        if not isinstance(v, str):
            return f"'{name}' must be text, not {v!r} ({_kind(v)})"
    elif hint == (str | None):
        if v is not None and not isinstance(v, str):
            return f"'{name}' must be text or null, not {v!r} ({_kind(v)})"
    elif hint is dict:
        if not isinstance(v, dict):
            return f"'{name}' must be an object, not {v!r} ({_kind(v)})"
    if name in LIMITS and not LIMITS[name].holds(v):
        return f"'{name}' must be {LIMITS[name].describe()}, not {v!r}"
    if name in CHOICES and v not in CHOICES[name]:
        return f"'{name}' must be one of {', '.join(CHOICES[name])}, not {v!r}"
    return None


def config_problem(cfg) -> str | None:
    """The first field of ``cfg`` whose type or range is wrong, or that does not fit the others; None if
    every field is valid. The types are the dataclass's annotations, the ranges ``LIMITS`` and ``CHOICES``."""
    for f in dataclasses.fields(cfg):
        problem = _field_problem(f.name, _HINTS[f.name], getattr(cfg, f.name))
        if problem:
            return problem
    if cfg.d_model % cfg.n_heads:
        return f"'n_heads' ({cfg.n_heads}) must divide 'd_model' ({cfg.d_model})"
    if cfg.steps > cfg.T:
        return f"'steps' ({cfg.steps}) must be at most 'T' ({cfg.T})"
    return None


def check_sampling(cfg, samples, steps, sampler) -> tuple[int, int, str]:
    """(samples, steps, sampler) for one prediction or export: None means the config's value; anything
    else must be in the config fields' ranges (steps at most ``cfg.T``). InputError otherwise."""
    from lgdkit.errors import InputError

    out = []
    for name, v in (("samples", samples), ("steps", steps), ("sampler", sampler)):
        v = getattr(cfg, name) if v is None else v
        if name != "sampler" and isinstance(v, float) and v.is_integer():
            v = int(v)
        problem = _field_problem(name, str if name == "sampler" else int, v)
        if problem is None and name == "steps" and v > cfg.T:
            problem = f"'steps' must be at most the model's T = {cfg.T}, not {v}"
        if problem:
            raise InputError(problem.replace(f"'{name}'", name, 1) + ".")
        out.append(v)
    return out[0], out[1], out[2]


@dataclass
class LGDConfig:
    # --- input ---
    image_size: int = 224
    """Side of the square (letterboxed) model input, pixels."""
    size_max_frac: float = 0.5
    """Largest grasp w or h the parameterisation covers, as a fraction of image_size."""

    # --- encoders ---
    vision: str = "efficientnet_lite0"
    """Vision backbone: efficientnet_lite0 | resnet50 | tiny (lgdkit.model.vision)."""
    vision_pretrained: bool = True
    """Load ImageNet weights for the backbone (from the installed weight package or vision_weights)."""
    vision_weights: str | None = None
    """Optional local state-dict file for the backbone (e.g. ResNet-50 weights)."""
    vision_freeze: str = "all"
    """Backbone training: all (frozen; features can be cached) | partial | none."""
    vision_multi_scale: bool = True
    """EfficientNet: concatenate the stride-32 stage (upsampled) to the stride-16 features."""
    vision_fine: bool = False
    """EfficientNet: also the stride-8 stage, space-to-depth onto the stride-16 grid (+160 channels)."""
    text: str = "minilm"
    """Text encoder: minilm | none (the paper's 'LGD (no text)': no prompt, plain grasp detection)."""
    text_max_len: int = 32
    """Prompt tokens kept (incl. [CLS] and [SEP])."""

    # --- fusion (ALBEF-style multimodal encoder) ---
    d_model: int = 256
    """Width of the fusion transformer (image and text tokens are projected to it)."""
    n_heads: int = 8
    image_layers: int = 1
    """Self-attention layers over image patches before fusion (context for CNN features)."""
    fusion_layers: int = 3
    """Multimodal layers: text self-attention, cross-attention to image patches, FFN (paper: 6)."""
    d_vl: int = 1024
    """ℓ: size of the joint vision-language vector z_vl*."""
    dropout: float = 0.1

    head: str = "lgd"
    """Grasp head: lgd (the paper's diffusion model) | grconvnet (the GR-ConvNet + text baseline)."""

    # --- denoiser f(x_t, t, x̃0, z_vl) ---
    d_ts: int = 32
    d_vlp: int = 256
    """d_vl of the paper: z_vl* is embedded to this size in the denoiser."""
    d_df: int = 256
    denoiser_hidden: int = 512
    denoiser_layers: int = 3
    use_x0_tilde: bool = True
    """Condition the denoiser on the attention-derived estimate x̃0 (ablation: False)."""
    denoiser_local: bool = False
    """lgdkit's option beyond the paper's f: the denoiser also reads the image token features at the current
    noisy grasp's centre (x_t / sqrt(ᾱ_t)): "look where you are". Off by default (the paper's f); on in the
    cpu preset, where with attention supervision it measured 0.375 vs 0.326 test success at 1000 steps
    (docs/benchmarks.md)."""

    # --- diffusion ---
    T: int = 1000
    sampler: str = "ddim"
    """Default sampler for predict: ddim | ddpm."""
    steps: int = 10
    """Default DDIM steps (ddpm always uses T)."""
    samples: int = 8
    """Default grasp samples K per query."""
    score_sigma: float = 0.15
    """Kernel width (grasp-vector units) of the agreement term of the ranking score."""
    score_head: bool = False
    """lgdkit's option beyond the paper: rank the K samples by a learned P(success) (``lgd.Scorer``) instead
    of the heuristic (attention at the centre x agreement). Trained after the model, on its own samples:
    ``lgdkit train --init MODEL --stage scorer`` (docs/benchmarks.md measures it)."""
    score_hidden: int = 256
    """Width of the learned scorer."""

    # --- loss ---
    lambda_contrastive: float = 1.0
    """Weight of L_contrastive (ablation: 0)."""
    contrastive_t: str = "late"
    """Timestep the contrastive term is evaluated at: T (the paper's equation as written) | sampled (the
    diffusion loss's t) | late (t ~ U[T/2, T], drawn on its own). With the cosine schedule ᾱ_T ≈ 0, so at
    t = T the term is ‖ε‖² - M with no gradient; at the sampled t its weight β² = ᾱ/(1-ᾱ) reaches ~10⁴ for
    small t and swamps the diffusion loss. "late" keeps the paper's premise (x̃0 and x_t are a contrastive
    pair late in the forward process, β² ≤ 1) and gives x̃0 a usable gradient."""
    lambda_align: float = 0.0
    """lgdkit's option beyond the paper: weight of a text-region alignment term (InfoNCE over the batch, both
    ways, at temperature ``align_tau``) between each sample's prompt (its projected token states, averaged)
    and its image tokens pooled over the ground-truth grasp centres; prompts nearly the same as the
    sample's own (cosine > 0.9) are not its negatives. 0 = off."""
    align_tau: float = 0.07
    """Temperature of the alignment term."""
    lambda_attention: float = 0.0
    """lgdkit's option beyond the paper: weight of an attention-supervision term, KL(p ‖ attention) between
    p, the distribution of the ground-truth grasp centres over the patch grid, and the [CLS] cross-attention
    map (the guiding region). The paper trains the map only through the losses above (0 = the paper); the labels
    it needs are the grasps themselves, so it works on every dataset format. On in the cpu preset (the
    embedded default model): docs/benchmarks.md measures it."""
    diffusion_repeats: int = 4
    """Noise draws (t, ε, GT grasp) per fused sample and step: fusion runs once, the cheap denoiser K times."""

    preset: str = "cpu"
    notes: dict = field(default_factory=dict)

    def __post_init__(self):
        # Types and ranges of every field, in one place: a config.json, --set FIELD=VALUE and the Python API
        # all build an LGDConfig, so a bad value is refused with one line before a model is built from it.
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if _HINTS[f.name] is float and isinstance(v, int) and not isinstance(v, bool):
                setattr(self, f.name, float(v))  # JSON writes 1.0 as 1
        problem = config_problem(self)
        if problem:
            from lgdkit.errors import InputError

            raise InputError(f"invalid model config: {problem}.")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict, where: str = "config.json") -> LGDConfig:
        """Rebuild a saved config; ModelFileError naming ``where`` for unknown fields or an invalid value."""
        from lgdkit.errors import InputError, ModelFileError

        if not isinstance(d, dict):
            raise ModelFileError(f"{where}: the model config must be a JSON object.")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ModelFileError(f"{where} has unknown fields {sorted(unknown)}: written by a newer lgdkit?")
        try:
            return cls(**d)
        except InputError as err:
            raise ModelFileError(f"{where}: {err}") from None


_HINTS = typing.get_type_hints(LGDConfig)

PRESETS: dict[str, dict] = {
    "tiny": dict(image_size=64, vision="tiny", vision_pretrained=False, d_model=64, n_heads=4, image_layers=0,
                 fusion_layers=1, d_vl=128, d_vlp=64, d_df=64, denoiser_hidden=128, denoiser_layers=2, T=1000, steps=5,
                 samples=4, dropout=0.0),
    # Sized for two CPU cores (about 0.4 s per batch of 64 x 4 diffusion draws): the frozen backbone's features
    # are cached, so the trained part is the fusion + denoiser; no extra image self-attention layers.
    # lambda_attention, denoiser_local: lgdkit's additions (see their docstrings), measured in the ablation table.
    "cpu": dict(d_model=128, n_heads=4, image_layers=0, fusion_layers=2, lambda_attention=0.5,
                denoiser_local=True),
    "paper": dict(vision="resnet50", vision_pretrained=False, vision_multi_scale=False, fusion_layers=6,
                  image_layers=0, d_model=256),
}


def make_config(preset: str = "cpu", **overrides) -> LGDConfig:
    if preset not in PRESETS:
        from lgdkit.errors import InputError

        raise InputError(f"unknown preset '{preset}': choose one of {', '.join(PRESETS)}.")
    return LGDConfig(preset=preset, **with_overrides(PRESETS[preset], overrides))


def with_overrides(fields: dict, overrides: dict) -> dict:
    """``fields`` with the non-None ``overrides`` applied; an override that is no LGDConfig field is an
    InputError (``--set FIELD=VALUE``)."""
    unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(LGDConfig)})
    if unknown:
        from lgdkit.errors import InputError

        raise InputError(f"LGDConfig has no field '{unknown[0]}' (--set FIELD=VALUE).")
    return {**fields, **{k: v for k, v in overrides.items() if v is not None}}
