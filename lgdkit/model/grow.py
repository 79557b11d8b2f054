"""Growing a model from a smaller one (``lgdkit train --init M --set ...``): the grown model starts out
computing exactly what ``M`` did, and every tensor of ``M`` must fit.
"""

from __future__ import annotations

import torch

from lgdkit.errors import InputError


def grow_layers(model, start) -> tuple[dict, tuple]:
    """``start``'s weights for ``model`` when ``model`` has more layers (``--init M --set fusion_layers=N`` or
    ``image_layers=N`` above M's) or more image-feature channels (``--set vision_fine=true``): the added layers
    start as the identity (pre-LN residual blocks whose output projections are zeroed) and the added channels'
    input weights at zero, so the grown model computes exactly what ``start`` did and training goes on from
    there. Added fusion layers go first (the last layer's cross-attention stays the guiding region); added
    image layers go last. A larger or smaller input (``--set image_size=N``) keeps the learned patch positions,
    bilinearly resampled to the new patch grid (``resample_positions``): each position embedding stays tied to
    the same place in the image. -> (state dict to load, state-dict prefixes of the added layers)."""
    weights = start.state_dict()
    head, old = model.core.head, start.cfg
    if model.cfg.head != "lgd" or old.head != "lgd":
        return weights, ()
    k_pos = "core.head.img_pos"  # another input size (--set image_size=N): the same positions, resampled
    if weights[k_pos].shape != head.img_pos.shape and weights[k_pos].shape[2] == head.img_pos.shape[2]:
        weights[k_pos] = resample_positions(weights[k_pos], head.grid)
    k_in = "core.head.img_proj.0.weight"
    w_old, w_new = weights[k_in], head.img_proj[0].weight
    if w_old.shape[1] < w_new.shape[1] and w_old.shape[0] == w_new.shape[0]:  # the old channels come first
        weights[k_in] = torch.cat([w_old, w_old.new_zeros(w_old.shape[0], w_new.shape[1] - w_old.shape[1])], 1)
    add_f = len(head.fusion) - old.fusion_layers
    new_img = range(old.image_layers, len(head.img_layers))
    grown = [f"core.head.fusion.{i}." for i in range(max(add_f, 0))]
    grown += [f"core.head.img_layers.{i}." for i in new_img]
    if add_f > 0:  # the init model's fusion layer i becomes layer i + add_f
        p = "core.head.fusion."

        def shifted(k: str) -> str:
            i, rest = k[len(p):].split(".", 1)
            return f"{p}{int(i) + add_f}.{rest}"

        weights = {(shifted(k) if k.startswith(p) else k): v for k, v in weights.items()}
    outputs = [lin for i in range(max(add_f, 0)) for lin in
               (head.fusion[i].self_attn.out_proj, head.fusion[i].cross_attn.out_proj, head.fusion[i].ffn[-1])]
    outputs += [lin for i in new_img for lin in (head.img_layers[i].self_attn.out_proj, head.img_layers[i].linear2)]
    with torch.no_grad():
        for lin in outputs:
            lin.weight.zero_()
            lin.bias.zero_()
    return weights, tuple(grown)


def resample_positions(pos: torch.Tensor, grid: int) -> torch.Tensor:
    """Patch position embeddings [1, g * g, d] of a g x g grid -> [1, grid * grid, d], bilinear over the
    image (cell centres aligned, as the patch grid's own coordinates are)."""
    g = int(round(pos.shape[1] ** 0.5))
    if g * g != pos.shape[1]:
        raise InputError(f"--init: {pos.shape[1]} patch positions are not a square grid.")
    square = pos.reshape(1, g, g, -1).permute(0, 3, 1, 2)
    out = torch.nn.functional.interpolate(square, size=(grid, grid), mode="bilinear", align_corners=False)
    return out.permute(0, 2, 3, 1).reshape(1, grid * grid, -1).contiguous()


def init_from(model, init: str, text_weights: str | None = None) -> None:
    """Load the weights of model ``init`` (a checkpoint or run directory, or 'default') into ``model``,
    growing layers and channels where ``model`` has more (``grow_layers``).

    Every init tensor must land somewhere, in its shape, and only the grown layers and the scorer start
    fresh; anything else (``--set d_model=...``, fewer layers or feature channels than the init model) is
    refused with ``InputError``.
    """
    from lgdkit.model.io import load_model

    start = load_model(init, text_weights=text_weights)
    weights, grown = grow_layers(model, start)
    own = model.state_dict()
    misfit = [f"{k} is {tuple(v.shape)} there, {tuple(own[k].shape)} here"
              for k, v in sorted(weights.items()) if k in own and own[k].shape != v.shape]
    misfit += sorted(k for k in weights if k not in own)
    misfit += sorted(k for k in own if k not in weights and not k.startswith(("core.head.scorer.", *grown)))
    if misfit:
        raise InputError(f"--init {init}: its weights do not fit the overridden config (e.g. {misfit[0]}).")
    model.load_state_dict(weights, strict=False)
