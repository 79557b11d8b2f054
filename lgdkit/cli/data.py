"""`lgdkit data`: generate, show, summarise and validate datasets."""

from __future__ import annotations

import argparse

from lgdkit.cli._common import add_format_arg, print_json
from lgdkit.errors import NotAvailableError

EPILOG = """examples:
  lgdkit data generate data/sim --scenes 200 --workers 2
  lgdkit data show data/sim --index 0 --out sample.png
  lgdkit data stats data/sim
  lgdkit data validate data/sim
  lgdkit data stats ~/datasets/cornell --format cornell
"""


def register(sub, verb: str, help_text: str) -> None:
    p = sub.add_parser(verb, help=help_text, description=help_text, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = p.add_subparsers(dest="data_action", metavar="ACTION")
    p.set_defaults(func=lambda args: p.print_help() or 2)

    g = actions.add_parser("generate", help="render a synthetic language-grasp dataset (pybullet)",
                           description="Render a synthetic dataset in the native format; re-running continues "
                                       "where a stopped run ended.")
    g.add_argument("out", metavar="OUT", help="output dataset directory")
    g.add_argument("--scenes", type=int, required=True, metavar="N", help="number of scenes")
    g.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    g.add_argument("--size", type=int, default=224, help="image size in pixels (default 224)")
    g.add_argument("--workers", type=int, default=1, help="parallel worker processes (default 1)")
    g.add_argument("--split", default="all", choices=["base", "new", "all"],
                   help="categories prompts target: base (seen), new (unseen) or all (default)")
    g.add_argument("--distractors", default="split", choices=["split", "all"],
                   help="categories of the other objects in a scene: those of --split (default) or all; "
                        "'--split base --distractors all' puts unseen-category objects, never prompted, "
                        "into training scenes, as Grasp-Anything++ does")
    g.add_argument("--style", default="randomized", choices=["plain", "randomized"],
                   help="looks: randomized textures/lights/camera (default) or plain")
    g.set_defaults(func=run_generate)

    s = actions.add_parser("show", help="draw one sample: target mask, ground-truth grasps, prompt")
    s.add_argument("dataset", metavar="DATASET", help="dataset directory")
    which = s.add_mutually_exclusive_group()
    which.add_argument("--index", type=int, default=None, metavar="I", help="sample index (default 0)")
    which.add_argument("--id", default=None, metavar="ID", help="sample id")
    s.add_argument("--out", required=True, metavar="PNG", help="output image")
    add_format_arg(s)
    s.set_defaults(func=run_show)

    t = actions.add_parser("stats", help="counts per category/part/colour/split, grasps and prompts per sample")
    t.add_argument("dataset", metavar="DATASET", help="dataset directory")
    t.add_argument("--json", action="store_true", help="print the statistics as one JSON object")
    add_format_arg(t)
    t.set_defaults(func=run_stats)

    v = actions.add_parser("validate", help="check a dataset; reports the first bad line with its number")
    v.add_argument("dataset", metavar="DATASET", help="dataset directory")
    add_format_arg(v)
    v.set_defaults(func=run_validate)


def run_generate(args) -> int:
    try:
        from lgdkit.data.synthetic import generate_dataset
    except ModuleNotFoundError as err:
        if err.name != "lgdkit.data.synthetic":
            raise
        raise NotAvailableError("'lgdkit data generate' is not built yet (issue 7).") from None
    summary = generate_dataset(args.out, args.scenes, seed=args.seed, size=args.size, workers=args.workers,
                               split=args.split, style=args.style, distractors=args.distractors)
    print_json(summary)
    print(f"next: lgdkit data show {args.out} --index 0 --out sample.png")
    return 0


def run_show(args) -> int:
    from lgdkit.data.inspect import show_sample

    path = show_sample(args.dataset, index=args.index, id=args.id, out=args.out, format=args.format)
    print(f"wrote {path}")
    return 0


def run_stats(args) -> int:
    from lgdkit.data.inspect import dataset_stats, format_stats

    stats = dataset_stats(args.dataset, format=args.format)
    if args.json:
        print_json(stats)
    else:
        print(format_stats(stats))
    return 0


def run_validate(args) -> int:
    from lgdkit.data.inspect import validate_dataset

    result = validate_dataset(args.dataset, format=args.format)
    print(f"{args.dataset}: valid {result['format']} dataset, "
          + ", ".join(f"{v} {k}" for k, v in result.items() if k != "format"))
    return 0
