"""`lgdkit eval`: the paper's metric (seen / unseen / H) and grounding figures for a model on a dataset."""

from __future__ import annotations

import argparse

from lgdkit.cli._common import add_format_arg, add_model_args, print_json

EPILOG = """\
--json fields: seen, unseen, H (top-1 success on base / new categories, the paper's test, and their harmonic
mean), success, n_seen, n_unseen, wrong_object_rate (top-1 centre on another object, from the segmentation)
and its wrong_object_seen / wrong_object_unseen, heldout_templates, any_of_k (some of the K samples
succeeds: the ranking's headroom), failures {wrong_object, no_object, angle, placement} (why the top-1
failed, fractions of all samples: success + failures = 1), per_source {source: {n, success, any_of_k}} (top-1
and any-of-K success per public dataset a sample came from, from a prompts.json sidecar; {} when no sample
names one), steps, samples, sampler, ms_per_query, per_query (the queries ran one at a time through the model's
predict(): --per-query, or a .ts / .pt2 export, whose K, steps and sampler are the ones it was exported with),
precision (--precision: the arithmetic of `lgdkit export --precision`: its Linear layers, and in bf16 the
vision convolutions, whose features are cached apart), jaws (--jaws: how a predicted rectangle's jaw size is
judged).

--jaws half-opening judges each predicted rectangle with jaws half its opening (h = w / 2), as the published
Cornell and Jacquard figures do (GG-CNN's evaluation, kept by GR-ConvNet); the default, model, judges the
rectangles as predicted (lgdkit's labels draw the pads' width). The grasps themselves are the same.

--shard K/N evaluates the batches b (of --batch-size samples, in dataset order) with b % N == K and prints
the shard's record (JSON: per-sample outcomes); --merge combines the N records into the figures of one run:
  lgdkit eval --model M --data D --shard 0/2 > eval_0.json     (and 1/2 elsewhere)
  lgdkit eval --merge eval_0.json eval_1.json"""


def register(sub, verb: str, help_text: str) -> None:
    p = sub.add_parser(verb, help=help_text, description=help_text, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_args(p)
    p.add_argument("--data", default=None, help="dataset directory (required unless --merge)")
    add_format_arg(p)
    p.add_argument("--steps", type=int, default=None, help="DDIM steps (default: the model's)")
    p.add_argument("--samples", type=int, default=None, help="grasp samples K per query (default: the model's)")
    p.add_argument("--sampler", default=None, choices=["ddim", "ddpm"],
                   help="ddpm runs all T steps (default: the model's, ddim; an export's is the one it was made with)")
    p.add_argument("--seed", type=int, default=0, help="sampler noise seed (default 0)")
    p.add_argument("--limit", type=int, default=None, help="evaluate the first N samples only")
    p.add_argument("--empty-prompt", action="store_true", help="ablation: replace every prompt by ''")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="also write pictures here: failures.png (why top-1 grasps failed) and samples.png (the "
                        "most confident successes and failures with their grasps)")
    p.add_argument("--calibrate", default=None, metavar="OUT",
                   help="instead of evaluating: fit the learned ranking's top-1 score to its outcomes on --data "
                        "(Platt scaling, rankings unchanged) and write the calibrated model to OUT, so --conf "
                        "reads as P(success); use a held-out set, and check it on another")
    p.add_argument("--batch-size", type=int, default=64, metavar="B",
                   help="queries sampled together (default 64); shards are whole batches")
    p.add_argument("--shard", default=None, metavar="K/N",
                   help="evaluate shard K of N only and print its record as JSON (combine with --merge)")
    p.add_argument("--merge", nargs="+", default=None, metavar="JSON",
                   help="combine the records of all N shards into the figures of one run (no model is run)")
    p.add_argument("--per-query", action="store_true",
                   help="run each query through the model's predict(), one at a time (what detect and the robot "
                        "loop run; always so for a .ts or .pt2 export): compare an export with its eager model "
                        "this way")
    p.add_argument("--precision", default="fp32", choices=["fp32", "bf16", "int8"],
                   help="evaluate a checkpoint with the arithmetic of `lgdkit export --precision` (default fp32)")
    p.add_argument("--jaws", default="model", choices=["model", "half-opening"],
                   help="judge each predicted rectangle's jaw size as predicted (default) or as half its opening, "
                        "the convention of the published Cornell and Jacquard figures")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.set_defaults(func=run)


def _fmt(x) -> str:
    return "-" if x is None else f"{x:.3f}"


def run(args) -> int:
    from lgdkit.errors import InputError
    from lgdkit.evaluate import evaluate, merge_shards

    if args.calibrate:
        from lgdkit.model.calibrate import calibrate

        if args.data is None or args.merge is not None or args.shard is not None:
            raise InputError("--calibrate fits on one dataset: give --data, without --merge and --shard.")
        res = calibrate(args.model, args.data, args.calibrate, format=args.format, steps=args.steps,
                        samples=args.samples, seed=args.seed, show_progress=not args.quiet)
        if args.json:
            print_json(res)
        else:
            print(f"score calibrated on {res['n']} samples of {args.data}: P = sigmoid({res['a']} logit + {res['c']}); "
                  f"mean score {res['mean_score_before']:.3f} -> {res['mean_score_after']:.3f} against success "
                  f"{res['success']:.3f}, calibration error {res['ece_before']:.3f} -> {res['ece_after']:.3f}")
            print(f"next: lgdkit eval --model {res['out']} --data OTHER_SET (check it where it was not fitted)")
        return 0

    if args.merge is not None:
        if args.shard is not None or args.data is not None:
            raise InputError("--merge combines shard records: give it without --data and --shard.")
        res = merge_shards(args.merge)
    elif args.data is None:
        raise InputError("Give --data (the dataset to evaluate on), or --merge with shard records.")
    else:
        res = evaluate(args.model, args.data, steps=args.steps, samples=args.samples, sampler=args.sampler,
                       seed=args.seed, format=args.format, limit=args.limit, empty_prompt=args.empty_prompt,
                       text_weights=args.text_weights, device=args.device, show_progress=not args.quiet,
                       out=args.out, shard=args.shard, batch_size=args.batch_size, per_query=args.per_query,
                       precision=args.precision, jaws=args.jaws)
    if args.json or args.shard is not None:
        print_json(res)
        return 0
    print(f"model {res['model']} on {res['data']} ({res['sampler']}, {res['steps']} steps, K={res['samples']}"
          + (", one query at a time" if res.get("per_query") else "")
          + (", jaws judged as half the opening" if res.get("jaws") == "half-opening" else "") + ")")
    print(f"  seen   {_fmt(res['seen'])}  (n={res['n_seen']})")
    print(f"  unseen {_fmt(res['unseen'])}  (n={res['n_unseen']})")
    print(f"  H      {_fmt(res['H'])}")
    print(f"  wrong-object rate {_fmt(res['wrong_object_rate'])}   held-out templates "
          f"{_fmt(res['heldout_templates'])} (n={res['n_heldout_templates']})   {res['ms_per_query']} ms/query")
    f = res["failures"]
    print(f"  failures: another object {f['wrong_object']:.3f}, no object {f['no_object']:.3f}, angle "
          f"{f['angle']:.3f}, placement {f['placement']:.3f}; some of the K samples succeeds {_fmt(res['any_of_k'])}")
    for name, r in res["per_source"].items():
        print(f"  source {name}: top-1 {_fmt(r['success'])}, some of the K succeeds {_fmt(r['any_of_k'])} (n={r['n']})")
    if "figures" in res:
        print(f"  pictures: {res['figures']['failures']}, {res['figures']['samples']}")
    return 0
