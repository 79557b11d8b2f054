"""``make demo``: the main job on the embedded default model, saying what it did at each step.

1. renders a fresh tabletop scene with the data generator (so no image has to ship with the package);
2. ``lgdkit detect`` on it for a prompt that names one object, writing an overlay with the attention map;
3. ``lgdkit grasp --backend sim "grasp the red mug" --trials 3``, recording a video of the trials.
Outputs go to ``out/demo/``.
"""

from __future__ import annotations

import sys
from pathlib import Path


def main(out_dir: str = "out/demo") -> int:
    from lgdkit.cli import main as cli
    from lgdkit.data.formats import open_dataset
    from lgdkit.data.synthetic import generate_dataset
    from lgdkit.model.io import DEFAULT_MODEL

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    have_model = (DEFAULT_MODEL / "config.json").exists()
    print(f"[demo] embedded default model: {'found at ' + str(DEFAULT_MODEL) if have_model else 'NOT installed'}")
    print("[demo] 1/3 rendering a tabletop scene with the synthetic data engine ...")
    generate_dataset(out / "scene", scenes=1, seed=2024, progress=False)
    sample = open_dataset(out / "scene")[0]
    print(f"[demo]     image {sample.image}, prompt: \"{sample.prompt}\"")
    rc = 0
    if have_model:
        print("[demo] 2/3 lgdkit detect on it (overlay with the prompt's attention map) ...")
        overlay = out / "detect.png"
        rc |= cli(["detect", str(sample.image), sample.prompt, "--top-k", "3", "--attention", "--out", str(overlay)])
        print(f"[demo]     overlay written to {overlay}")
    else:
        print("[demo] 2/3 skipped detect: no default model (run `make default-model`).")
    video = out / "grasp.mp4"
    detector = "model" if have_model else "oracle"
    print(f"[demo] 3/3 lgdkit grasp --backend sim with the {detector} detector, recording {video} ...")
    # three trials (three scenes), so the summary line shows a rate rather than one draw
    args = ["grasp", "--backend", "sim", "grasp the red mug", "--detector", detector, "--trials", "3",
            "--record", str(video), "--json"]
    rc |= cli(args)
    print(f"[demo] done: overlay and video in {out}/ (video: {video})")
    return rc


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))

