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
