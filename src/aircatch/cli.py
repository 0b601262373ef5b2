"""The `aircatch` command line.  Every error aircatch raises on purpose becomes one line on
stderr and exit status 2."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from aircatch.errors import AircatchError  # noqa: E402


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from aircatch.config import available_scenarios

    items = available_scenarios()
    if args.json:
        print(json.dumps(items, indent=2))
    else:
        width = max(len(n) for n in items)
        for name, desc in items.items():
            print(f"{name:{width}s}  {desc}")
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from aircatch.config import load_scenario

    sc = load_scenario(args.file)
    print(f"{args.file}: valid scenario {sc.name!r} with {len(sc.uavs)} UAV(s), target pattern "
          f"{sc.target.pattern.type}, wind {sc.wind.mean_speed_mps} m/s")
    return 0


def _cmd_world(args: argparse.Namespace) -> int:
    from aircatch.config import load_scenario
    from aircatch.experiments.world_run import run_world, write_summary

    sc = load_scenario(args.scenario, seed=args.seed)
    out = Path(args.out) if args.out else None
    video = args.video or (out / "world.mp4" if out else None)
    plot = out / "trajectory.png" if out else None
    result = run_world(sc, args.duration, video=video, plot=plot, progress=not args.json)
    if out:
        write_summary(result, out / "summary.json")
    print(json.dumps(result.to_dict(), indent=2) if args.json else result.summary_text())
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from aircatch.config import load_scenario
    from aircatch.experiments.mission_run import CameraMode, run_mission
    from aircatch.experiments.run_outputs import RunRecorder

    sc = load_scenario(args.scenario, seed=args.seed)
    out = Path(args.out or f"runs/{sc.name}-seed{sc.seed}-{args.camera}")
    rec = RunRecorder(out, video=not args.no_video)
    result = run_mission(sc, camera=CameraMode(args.camera), hooks=[rec], progress=not args.json)
    rec.finish(result)
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
    else:
        print(f"{sc.name} seed {result.seed} ({result.camera} cameras): {result.cause}"
              + (f" at {result.capture_time_s:.1f} s" if result.captured else "")
              + f", {result.attempts} attempt(s), closest to the target drone {result.min_clearance_m:.2f} m; "
              f"{result.duration_s:.0f} s simulated in {result.wall_s:.0f} s")
        print(f"outputs in {out}/: summary.json trajectory.png range.png run.mcap"
              + ("" if args.no_video else " mission.mp4"))
    return 0 if result.captured else 1


def _cmd_campaign(args: argparse.Namespace) -> int:
    from aircatch.config import load_scenario
    from aircatch.experiments.campaign import run_campaign, save_campaign
    from aircatch.experiments.mission_run import CameraMode

    sc = load_scenario(args.scenario)
    summary = run_campaign(sc, args.trials, workers=args.workers, camera=CameraMode(args.camera),
                           first_seed=args.first_seed, progress=not args.json)
    out = Path(args.out or f"runs/campaign-{sc.name}-{args.camera}-{args.trials}")
    save_campaign(summary, out)
    if args.json:
        from dataclasses import asdict

        d = asdict(summary)
        d.pop("runs")
        print(json.dumps(d, indent=2))
    else:
        print(summary.table())
        print(f"\n{summary.trials} runs in {summary.wall_s:.0f} s; saved in {out}/")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from aircatch.experiments.reproduce import reproduce

    rep = reproduce(args.trials, args.render_trials, args.workers, Path(args.out), progress=True)
    print(rep.markdown())
    print(f"report written to {args.out}/report.md")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.what == "world":
        from aircatch.experiments.bench_world import bench_world

        r = bench_world(seconds=args.seconds, render_seconds=args.render_seconds)
        if args.json:
            print(json.dumps(r, indent=2))
        else:
            print(f"physics + control, {r['uavs']} UAVs + target, {r['physics_rate_hz']:.0f} Hz physics: "
                  f"{r['physics_control_rtf']:.1f}x real time")
            print(f"with {r['cameras']} cameras at {r['resolution']} and {r['camera_rate_hz']:.0f} Hz: "
                  f"{r['with_cameras_rtf']:.2f}x real time ({r['render_ms_per_frame']:.1f} ms per frame)")
        return 0
    raise AircatchError(f"unknown benchmark {args.what!r}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="aircatch", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("scenarios", help="list the packaged scenarios")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=_cmd_scenarios)

    s = sub.add_parser("validate", help="check a scenario file")
    s.add_argument("file")
    s.set_defaults(func=_cmd_validate)

    s = sub.add_parser("world", help="fly a scenario's world (UAVs hold their take-off positions)")
    s.add_argument("scenario", help="packaged scenario name or YAML file")
    s.add_argument("--duration", type=float, default=20.0, help="simulated seconds (default 20)")
    s.add_argument("--seed", type=int, default=None)
    s.add_argument("--video", default=None, help="MP4 file: chase view plus the UAV cameras")
    s.add_argument("--out", default=None, help="folder for summary.json, trajectory.png (and world.mp4)")
    s.add_argument("--json", action="store_true", help="print the summary as JSON")
    s.set_defaults(func=_cmd_world)

    s = sub.add_parser("run", help="fly one mission and write its outputs folder")
    s.add_argument("scenario")
    s.add_argument("--seed", type=int, default=None)
    s.add_argument("--camera", choices=["render", "model"], default="model",
                   help="rendered images through the vision pipeline, or the fast camera model")
    s.add_argument("--out", default=None, help="output folder (default runs/<scenario>-seed<N>-<camera>)")
    s.add_argument("--no-video", action="store_true", help="skip the MP4 (faster in model mode)")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=_cmd_run)

    s = sub.add_parser("campaign", help="N seeded missions in parallel; success rate and causes")
    s.add_argument("scenario")
    s.add_argument("--trials", type=int, default=20)
    s.add_argument("--workers", type=int, default=1)
    s.add_argument("--camera", choices=["render", "model"], default="model")
    s.add_argument("--first-seed", type=int, default=0)
    s.add_argument("--out", default=None)
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=_cmd_campaign)

    s = sub.add_parser("reproduce", help="the paper's three experiments as campaigns, with a report")
    s.add_argument("--trials", type=int, default=200)
    s.add_argument("--render-trials", type=int, default=10)
    s.add_argument("--workers", type=int, default=1)
    s.add_argument("--out", default="runs/reproduce")
    s.set_defaults(func=_cmd_reproduce)

    s = sub.add_parser("bench", help="benchmarks that print figures")
    s.add_argument("what", choices=["world"])
    s.add_argument("--seconds", type=float, default=20.0, help="simulated seconds to time")
    s.add_argument("--render-seconds", type=float, default=5.0,
                   help="simulated seconds to time with the cameras rendering")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=_cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except AircatchError as e:
        print(f"aircatch: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("aircatch: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
