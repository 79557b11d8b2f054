"""`lgdkit calibrate`: boards, camera intrinsics, camera-robot (hand-eye) calibration.

    lgdkit calibrate board --out calib/board.png [--paper a4|letter] [--squares 7x5 --square-mm 40 --marker-mm 30]
    lgdkit calibrate --backend sim [--mode eye-to-hand|eye-in-hand] [--views N] [--out calib/sim.json] [--json]
    lgdkit calibrate --poses poses.csv --images DIR --robot PROFILE [--mode ...] [--out FILE]
    lgdkit calibrate --backend robot --robot-backend NAME --robot PROFILE --targets targets.csv [--camera 0]
    lgdkit calibrate intrinsics --images DIR [--out calib/camera.json]
"""

from __future__ import annotations

from lgdkit.cli._common import print_json


def register(sub, verb: str, help_text: str) -> None:
    p = sub.add_parser(verb, help=help_text, description=__doc__.split("\n\n", 1)[1],
                       formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("action", nargs="?", default="hand-eye", choices=["hand-eye", "board", "intrinsics"],
                   help="hand-eye (default): camera-robot calibration; board: write a printable board; "
                        "intrinsics: camera only, from --images")
    p.add_argument("--out", default=None, help="output file (board: .png, its spec .json is written beside it, "
                   "default calib/board.png; a calibration: .json, default runs/calibrate/<backend>N/calibration.json)")
    g = p.add_argument_group("board")
    g.add_argument("--squares", default="7x5", help="columns x rows of squares (default 7x5)")
    g.add_argument("--square-mm", type=float, default=None,
                   help="square side in mm (default 40; with --paper, the largest that fits)")
    g.add_argument("--marker-mm", type=float, default=None, help="marker side in mm (default 3/4 of the square)")
    g.add_argument("--paper", default=None, choices=["a4", "letter"],
                   help="lay the board out on a whole page of this paper (default: the board and its margin only)")
    g.add_argument("--dictionary", default="DICT_5X5_100", help="ArUco dictionary (default DICT_5X5_100)")
    g.add_argument("--px-per-mm", type=float, default=10.0, help="print resolution (default 10 = 254 dpi)")
    g = p.add_argument_group("calibration")
    g.add_argument("--backend", default=None, choices=["sim", "files", "robot"],
                   help="sim (pybullet rig), files (--poses + --images) or robot (a live backend, --targets); "
                        "default: files if --poses, else sim")
    g.add_argument("--mode", default="eye-to-hand", choices=["eye-to-hand", "eye-in-hand"],
                   help="eye-to-hand: fixed camera, board on the flange; eye-in-hand: camera on the flange")
    g.add_argument("--views", type=int, default=15, help="number of robot poses in sim (default 15)")
    g.add_argument("--seed", type=int, default=0, help="seed of the sim pose generator")
    g.add_argument("--board", default=None,
                   help="board spec JSON (default: the 7x5 40/30 mm board; in sim, a 5x4 DICT_4X4_50 board "
                        "for cameras under 400 px)")
    g.add_argument("--poses", default=None, help="CSV: image,x_m,y_m,z_m,qx,qy,qz,qw (flange in robot base)")
    g.add_argument("--images", default=None, help="folder of the images named in --poses (or for intrinsics)")
    g.add_argument("--robot", default=None,
                   help="robot profile: sim loads it (default iiwa_2f85_sim); files records it (required)")
    g.add_argument("--method", default="auto",
                   help="hand-eye method: auto (best reprojection), tsai, park, horaud, andreff, daniilidis, "
                        "shah, li")
    g.add_argument("--distortion", default="radial", choices=["none", "radial", "standard", "full"],
                   help="distortion terms to estimate (radial: k1 k2; standard: + p1 p2; full: + k3)")
    g.add_argument("--intrinsics", default=None, help="use K/dist from this intrinsics or calibration file")
    g.add_argument("--no-joint-intrinsics", action="store_true",
                   help="do not refine K together with the hand-eye transform")
    g.add_argument("--robot-backend", default="sim", help="live: registered robot backend family (default sim)")
    g.add_argument("--targets", default=None, help="live: CSV of flange target poses x_m,y_m,z_m,qx,qy,qz,qw")
    g.add_argument("--camera", type=int, default=None,
                   help="live: OpenCV camera index (default: the robot backend's own camera)")
    g.add_argument("--settle-s", type=float, default=0.5, help="live: wait after each move (default 0.5 s)")
    g.add_argument("--save-views", default=None, help="also write the captured images + poses.csv here")
    g.add_argument("--json", action="store_true", help="print the result as one JSON line")
    p.epilog = ("Without --out a calibration is written to runs/calibrate/<backend>/calibration.json, numbered "
                "(<backend>2, ...) so none is overwritten; the command prints the path.")
    p.set_defaults(func=run)


def _summary(report: dict) -> str:
    name = "T_base_camera" if report["mode"] == "eye-to-hand" else "T_flange_camera"
    T = report[name]
    r = report["residuals"]
    K = report["K"]
    lines = [
        f"{report['mode']} calibration, {report['views']['used']} of {report['views']['total']} views, "
        f"method {report['method']}",
        f"  {name} translation (m): {T[0][3]:+.4f} {T[1][3]:+.4f} {T[2][3]:+.4f}",
        f"  K: fx {K[0][0]:.2f} fy {K[1][1]:.2f} cx {K[0][2]:.2f} cy {K[1][2]:.2f} px",
        f"  reprojection {r['reprojection_rms_px']:.3f} px RMS; methods agree within "
        f"{report['methods']['spread_from_chosen']['max_translation_mm']:.2f} mm / "
        f"{report['methods']['spread_from_chosen']['max_rotation_deg']:.3f} deg",
    ]
    for s in report["views"]["skipped"]:
        lines.append(f"  skipped {s['view']}: {s['reason']}")
    if "error_vs_truth" in report:
        e = report["error_vs_truth"]
        lines.append(f"  error vs sim truth: {e['translation_mm']:.2f} mm, {e['rotation_deg']:.3f} deg")
    if "out" in report:
        lines.append(f"wrote {report['out']} and its residuals figure {report['figure']}; {next_step(report)}")
    else:
        lines.append("not saved: pass --out FILE to write the calibration")
    return "\n".join(lines)


def next_step(report: dict) -> str:
    """What to run with the calibration just written: a command that runs as printed, or why there is none.

    ``lgdkit grasp --calib`` takes an eye-to-hand calibration of a profile whose camera is fixed."""
    from lgdkit.backends.config import load_profile
    from lgdkit.errors import LgdkitError

    profile, out = report.get("robot_profile"), report["out"]
    try:
        fixed = load_profile(profile).camera.source == "fixed"
    except LgdkitError:  # a profile this machine does not have (a calibration from files)
        fixed = False
    if report["mode"] == "eye-to-hand" and fixed:
        return f"use it with: lgdkit grasp --robot {profile} --calib {out}"
    why = ("an eye-in-hand calibration" if report["mode"] != "eye-to-hand"
           else f"profile {profile} has no fixed camera")
    return (f"lgdkit grasp --calib cannot use it ({why}); for one it can, run: lgdkit calibrate --backend sim "
            "--robot iiwa_2f85_sim_fixed_camera --out calib/sim_fixed.json")


def run(args) -> int:
    from lgdkit import calibration
    from lgdkit.calibration.board import parse_squares

    if args.action == "board":
        report = calibration.write_board(args.out or "calib/board.png", parse_squares(args.squares),
                                         args.square_mm, args.marker_mm, args.dictionary, args.px_per_mm,
                                         paper=args.paper)
        if args.json:
            print_json(report)
        else:
            w, h = report["print_size_mm"]
            page = f"{report['paper']}, " if "paper" in report else ""
            print(f"wrote {report['image']} ({page}{w:g} x {h:g} mm at {report['dpi']:g} dpi) and {report['spec']}")
            print(f"print it at 100 % (actual size, no fit-to-page), then check with a ruler: one square must "
                  f"measure {report['check_square_mm']:g} mm; if it does not, put the measured side in "
                  f"{report['spec']} (square_m)")
            from lgdkit.calibration.board import PAPER_MM

            if "paper" not in report and not any(sorted((w, h)) <= sorted(size) for size in PAPER_MM.values()):
                print("it is larger than A4 and Letter: for a home printer pass --paper a4 (or letter)")
        return 0
    if args.action == "intrinsics":
        if args.images is None:
            from lgdkit.errors import InputError

            raise InputError("'lgdkit calibrate intrinsics' needs --images DIR.")
        report = calibration.calibrate_camera(args.images, args.out, args.board, args.distortion)
        if args.json:
            print_json(report)
        else:
            K = report["K"]
            print(f"intrinsics from {report['views']['used']} of {report['views']['total']} images: fx {K[0][0]:.2f}"
                  f" fy {K[1][1]:.2f} cx {K[0][2]:.2f} cy {K[1][2]:.2f} px, RMS {report['rms_px']:.3f} px"
                  + (f"; wrote {report['out']}" if "out" in report else ""))
        return 0
    backend = args.backend or ("files" if args.poses else "sim")
    out = args.out
    if out is None:  # every calibration is kept: runs/calibrate/<backend>N/calibration.json
        from lgdkit.runs import next_run_dir

        out = next_run_dir("calibrate", backend) / "calibration.json"
    report = calibration.calibrate(
        backend=backend, mode=args.mode, n_views=args.views, out=out, seed=args.seed, board=args.board,
        poses=args.poses, images=args.images, robot_profile=args.robot, method=args.method,
        distortion=args.distortion, intrinsics=args.intrinsics, joint_intrinsics=not args.no_joint_intrinsics,
        robot_backend=args.robot_backend, targets=args.targets, camera=args.camera, settle_s=args.settle_s,
        save_views=args.save_views)
    if args.json:
        print_json(report)
    else:
        print(_summary(report))
    return 0
