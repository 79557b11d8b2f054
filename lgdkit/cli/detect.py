"""`lgdkit detect`: grasps for a prompt on an image, a folder, a video, a camera, or a batch file."""

from __future__ import annotations

from lgdkit.cli._common import add_model_args, print_json
from lgdkit.errors import InputError

EPILOG = """examples:
  lgdkit detect mug.png "grasp the mug by its handle"
  lgdkit detect shelf/ "pick up the red cup" --json --out overlays/
  lgdkit detect pier.jpg "grasp the glasses" --conf 0.5     (no grasp that likely to succeed: no rows)
  lgdkit detect clip.mp4 "grasp the knife handle" --out tracked.mp4 --attention
  lgdkit detect --camera 0 "grasp the banana" --out live.avi
  lgdkit detect --batch queries.jsonl --json     (lines: {"image": ..., "prompt": ..., "id": ...})
"""


def register(sub, verb: str, help_text: str) -> None:
    import argparse

    p = sub.add_parser(verb, help=help_text, description=help_text, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", nargs="?", metavar="SOURCE",
                   help="an image file, a folder of images or a video file (omit with --camera / --batch)")
    p.add_argument("prompt", nargs="?", metavar="PROMPT", help="what to grasp, in words")
    add_model_args(p)
    p.add_argument("--camera", type=int, default=None, metavar="INDEX", help="read frames from OpenCV camera INDEX")
    p.add_argument("--batch", default=None, metavar="PAIRS.jsonl",
                   help='one query per line: {"image": path, "prompt": text, "id": ...}; paths relative to the file')
    p.add_argument("--top-k", type=int, default=None, metavar="N", help="report the N best grasps (default: all)")
    p.add_argument("--conf", type=float, default=None, metavar="P",
                   help="report only grasps scoring at least P (0-1; the default model's score is its learned "
                        "P(success)); none that high is a normal answer: no rows, [] in --json, exit 0")
    p.add_argument("--samples", type=int, default=None, metavar="K", help="grasps sampled per query (model default)")
    p.add_argument("--steps", type=int, default=None, metavar="S", help="DDIM denoising steps (model default)")
    p.add_argument("--seed", type=int, default=0, help="sampler noise seed, for reproducible grasps (default 0)")
    p.add_argument("--depth", default=None, metavar="FILE",
                   help="depth map of the image (.npy metres, 16-bit PNG/TIFF millimetres): adds depth_m per grasp")
    p.add_argument("--out", default=None, metavar="PATH",
                   help="overlay picture (image), folder (folder / batch) or .mp4/.avi (video / camera)")
    p.add_argument("--attention", action="store_true", help="draw the prompt's attention map on the --out overlay")
    p.add_argument("--json", action="store_true", help="one JSON object per image / frame / query on stdout")
    p.add_argument("--max-frames", type=int, default=None, metavar="N", help="stop a video / camera after N frames")
    p.set_defaults(func=run)


def run(args) -> int:
    from lgdkit import detect as api

    common = dict(model=args.model, top_k=args.top_k, samples=args.samples, steps=args.steps, seed=args.seed,
                  out=args.out, attention=args.attention, device=args.device, text_weights=args.text_weights,
                  conf=args.conf)
    if args.batch is not None:
        if args.source is not None or args.camera is not None or args.depth is not None:
            raise InputError("--batch takes its images and prompts from the file: give no SOURCE, PROMPT, "
                             "--camera or --depth.")
        results = api.detect_batch(args.batch, **common)
    else:
        source, prompt = args.source, args.prompt
        if args.camera is not None:
            if prompt is not None:
                raise InputError("with --camera give only the PROMPT, not a SOURCE.")
            source, prompt = None, source
        if prompt is None:
            raise InputError('give a SOURCE and a PROMPT, e.g. lgdkit detect mug.png "grasp the mug handle".')
        results = api.detect(source, prompt, camera=args.camera, depth=args.depth, max_frames=args.max_frames,
                             **common)
    failed = 0
    for det in results:
        failed += det.error is not None
        if args.json:
            print_json(det.to_json())
        elif det.frame is not None:
            print(api.format_frame_line(det), flush=True)
        else:
            print(api.format_table(det), flush=True)
    return 2 if failed else 0
