"""`lgdkit grasp`: the grasp loop on a robot backend (``lgdkit.grasping.run_trials``)."""

from __future__ import annotations

import sys

from lgdkit.backends import available_robots
from lgdkit.cli._common import print_json


def register(sub, verb: str, help_text: str) -> None:
    p = sub.add_parser(verb, help=help_text, description=help_text)
    p.add_argument("prompt", nargs="?", default=None,
                   help="the instruction, e.g. 'grasp the red mug' (omitted: each trial draws one from its scene)")
    p.add_argument("--backend", default="sim", choices=available_robots(),
                   help="robot backend: sim (pybullet; judges trials by ground truth), fake (in-memory twin), "
                        "replay (the fake arm and gripper, camera frames played back from --replay), or any "
                        "registered one")
    p.add_argument("--robot", default="iiwa_2f85_sim", help="robot profile: robots/NAME.toml or a path")
    p.add_argument("--scene", default="single", choices=["single", "cluttered"],
                   help="one object, or 5-8 objects with same-category distractors")
    p.add_argument("--seed", type=int, default=0, help="scene seed (trial i uses seed and i)")
    p.add_argument("--trials", type=int, default=1, help="number of trials")
    p.add_argument("--detector", default="model", choices=["model", "oracle"],
                   help="the LGD model, or ground-truth grasps from the simulator")
    p.add_argument("--model", default="default", help="'default' (embedded model) or a checkpoint directory")
    p.add_argument("--samples", type=int, default=None, help="grasp samples per detection (K; default: the model's)")
    p.add_argument("--frames", type=int, default=None,
                   help="frames fused by the grasp tracker per detection (default: 3 for the model, 1 for the oracle)")
    p.add_argument("--gripper", default=None, choices=["sim", "can"],
                   help="the backend's own gripper (default), or the CAN driver (on the sim: to a simulated CAN "
                        "gripper)")
    p.add_argument("--calib", default=None, help="calibration file (T_base_camera, K); else the sim's ground truth")
    p.add_argument("--json", action="store_true", help="one JSON line per trial and a summary line")
    p.add_argument("--record", default=None, metavar="OUT.mp4", help="write a video with the detected grasp")
    p.add_argument("--record-frames", default=None, metavar="DIR",
                   help="write every camera frame (RGB, depth, K, T_base_camera) to DIR, for --backend replay")
    p.add_argument("--replay", default=None, metavar="DIR",
                   help="the frame recording that --backend replay plays back")
    p.add_argument("--gui", action="store_true", help="show the pybullet GUI (needs a display)")
    p.add_argument("--assets", default=None, metavar="DIR",
                   help="an asset library (lgdkit data assets build): real objects join the scenes")
    p.set_defaults(func=run)


def run(args) -> int:
    from lgdkit.grasping import run_trials, summarize

    def on_trial(r) -> None:
        if args.json:
            print_json(r.to_json())
            return
        if r.success is None:
            verdict = f"not judged: {r.reason}"
        else:
            verdict = "success" if r.success else f"failure: {r.failure}{' (' + r.reason + ')' if r.reason else ''}"
        t = r.timings
        target = f" (target {r.target})" if r.target else ""
        clock = f", {t['sim']:.1f} s simulated" if "sim" in t else ""
        sys.stdout.write(f"trial {r.trial}: '{r.prompt}'{target} -> {verdict}"
                         f"{'; lifted ' + r.lifted if r.lifted and not r.success else ''}"
                         f" [{t.get('total', 0):.1f} s wall{clock}; T_base_camera from {r.T_base_camera_source}]\n")
        sys.stdout.flush()

    results = run_trials(args.prompt, backend=args.backend, scene=args.scene, seed=args.seed, trials=args.trials,
                         detector=args.detector, model=args.model, gripper=args.gripper, calib=args.calib,
                         record=args.record, gui=args.gui, profile=args.robot, samples=args.samples, frames=args.frames,
                         on_trial=on_trial, assets=args.assets, record_frames=args.record_frames,
                         replay=args.replay)
    summary = summarize(results)
    if args.json:
        print_json(summary)
    else:
        rate, unjudged = summary["success_rate"], summary.get("unjudged", 0)
        rate_text = "no verdict" if rate is None else f"success rate {rate:.2f}"
        note = f" ({unjudged} not judged: the backend has no ground truth)" if unjudged else ""
        sys.stdout.write(f"{rate_text} over {summary['trials']} trial(s){note}, "
                         f"mean {summary['mean_trial_s']:.1f} s per trial\n")
        if args.record:
            sys.stdout.write(f"video: {args.record}\n")
    return 0
