"""lgdkit: language-driven grasp detection, from a camera image and a sentence to an executed grasp.

The Python API mirrors the CLI verbs one-to-one; see docs/architecture.md.
"""

__version__ = "0.1.0"


def load_model(name_or_path: str = "default", device: str = "cpu", text_weights: str | None = None):
    """Load an LGD model: ``"default"`` (the embedded model) or a checkpoint directory.

    Returns an ``lgdkit.model.lgd.LGD`` ready for ``model.predict(image, prompt)``; a ``.ts`` path (a
    TorchScript export) gives an ``lgdkit.export.ExportedPredictor`` and a ``.pt2`` path (``lgdkit export
    --format pt2``) an ``lgdkit.export_pt2.Pt2Predictor``, with the same ``predict`` contract. This is the one
    place that tells them apart (``lgdkit.model.io`` loads checkpoints only).
    """
    if str(name_or_path).endswith(".pt2"):
        from lgdkit.export_pt2 import Pt2Predictor

        return Pt2Predictor(name_or_path)
    if str(name_or_path).endswith(".ts"):
        from lgdkit.export import ExportedPredictor

        return ExportedPredictor(name_or_path)
    from lgdkit.model.io import load_model as _load

    return _load(name_or_path, device=device, text_weights=text_weights)
