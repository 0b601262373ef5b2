"""The `aircatch` command line.  Every error aircatch raises on purpose becomes one line on
stderr and exit status 2."""

from __future__ import annotations

import argparse
import json
import math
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
    from aircatch.experiments.mission_run import CameraMode
    from aircatch.experiments.run_outputs import record_run, run_folder

    sc = load_scenario(args.scenario, seed=args.seed)
    out = Path(args.out) if args.out else run_folder(f"{sc.name}-seed{sc.seed}-{args.camera}")
    result = record_run(sc, out, CameraMode(args.camera), video=not args.no_video, progress=not args.json)
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
    else:
        print(f"{sc.name} seed {result.seed} ({result.camera} cameras): {result.cause}"
              + (f" at {result.capture_time_s:.1f} s" if result.captured else "")
              + (f" ({result.collision_detail})" if result.collision_detail else "")
              + f", {result.attempts} attempt(s), closest to the target drone {result.min_clearance_m:.2f} m"
              + ("" if result.min_separation_m is None else
                 f", closest between our UAVs {result.min_separation_m:.2f} m")
              + f"; {result.duration_s:.0f} s simulated in {result.wall_s:.0f} s")
        print(f"outputs in {out}/: summary.json trajectory.png range.png run.mcap"
              + ("" if args.no_video else " mission.mp4"))
    # A mission that did not capture is a result (its cause is in the summary), not an error.
    return 0


def _ray_backend(args: argparse.Namespace):
    """The Ray backend the command line asks for, or None for the local process pool."""
    from aircatch.experiments.trial_pool import RayBackend

    if args.backend != "ray":
        if args.address is not None:
            raise AircatchError("--address names a Ray cluster: give --backend ray with it")
        return None
    return RayBackend(args.address)


def _add_backend_args(s: argparse.ArgumentParser) -> None:
    s.add_argument("--backend", choices=["process", "ray"], default="process",
                   help="local worker processes (default) or a Ray cluster (pip install 'aircatch[cluster]')")
    s.add_argument("--address", default=None,
                   help="with --backend ray: a running cluster's address (default: start a local one of --workers CPUs)")


def _cmd_campaign(args: argparse.Namespace) -> int:
    from aircatch.config import load_scenario
    from aircatch.experiments.campaign import run_campaign, save_campaign
    from aircatch.experiments.mission_run import CameraMode
    from aircatch.experiments.run_outputs import run_folder

    sc = load_scenario(args.scenario)
    summary = run_campaign(sc, args.trials, workers=args.workers, camera=CameraMode(args.camera),
                           first_seed=args.first_seed, progress=not args.json, ray=_ray_backend(args))
    out = Path(args.out) if args.out else run_folder(f"campaign-{sc.name}-{args.camera}-{args.trials}")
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


def _cmd_sensitivity(args: argparse.Namespace) -> int:
    from aircatch.config import load_scenario
    from aircatch.experiments.run_outputs import run_folder
    from aircatch.experiments.sensitivity import sensitivity
    from aircatch.experiments.trial_pool import ray_session

    sc = load_scenario(args.scenario)
    out = Path(args.out) if args.out else run_folder(f"sensitivity-{sc.name}-{args.trials}")
    ray = _ray_backend(args)
    with ray_session(ray, args.workers):
        res = sensitivity(sc, args.trials, args.workers, out, tuple(args.row) if args.row else None, ray=ray)
    print(res.markdown())
    print(f"table written to {out}/sensitivity.md")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from aircatch.config import load_scenario
    from aircatch.experiments.mission_run import CameraMode
    from aircatch.experiments.run_outputs import run_folder
    from aircatch.experiments.sweep import parse_param, run_sweep

    sc = load_scenario(args.scenario)
    params = [parse_param(p) for p in args.param or []]
    out = Path(args.out) if args.out else run_folder(f"sweep-{sc.name}")
    res = run_sweep(sc, params, args.trials, out, workers=args.workers, draws=args.draws,
                    draw_seed=args.draw_seed, camera=CameraMode(args.camera), progress=True,
                    ray=_ray_backend(args))
    print(res.table())
    total = len(res.points) * args.trials
    print(f"\n{len(res.rows)} of {total} trials done ({res.wall_s:.0f} s this time); table in {out}/sweep.parquet")
    if res.interrupted:
        print("stopped: run the same command again to go on from here", file=sys.stderr)
        return 130
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from aircatch.experiments.reproduce import reproduce

    rep = reproduce(args.trials, args.render_trials, args.workers, Path(args.out), progress=True,
                    ablation_trials=args.ablation_trials)
    print(rep.markdown())
    print(f"report written to {args.out}/report.md")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from aircatch.experiments.results_page import DEFAULT_REPLAYS, ReportOptions, write_report

    opts = ReportOptions(replays=DEFAULT_REPLAYS if args.replay is None else args.replay, videos=args.videos,
                         workers=args.workers, scenario_files=tuple(args.scenario or ()),
                         replay_render=args.replay_render, progress=True)
    rep = write_report(Path(args.dir), Path(args.out) if args.out else None, opts)
    failed = sum(len(s.failed) for s in rep.sections)
    print(f"{len(rep.sections)} section(s), {failed} failed trial(s), {rep.flown} replayed now; page: {rep.page}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.what == "perception":
        from aircatch.perception.bench import bench_perception

        r = bench_perception(n_frames=args.frames, drone_frames=max(args.frames // 6, 10))
        if args.json:
            print(json.dumps(r, indent=2))
        else:
            b, d = r["ball"], r["drone"]
            print(f"ball detection + tracking, 640x480, one core: {b['fps']:.0f} frames/s "
                  f"({b['detect_ms']:.2f} ms detect + {b['track_ms']:.2f} ms track per frame; "
                  f"{b['fps_cpu']:.0f} frames/s of CPU time)")
            print(f"drone detector, {d['frame'][0]}x{d['frame'][1]} -> {d['input_size']} px input, "
                  f"{d['threads']} thread: {d['fps']:.0f} frames/s ({d['ms_median']:.1f} ms median)")
        return 0
    if args.what == "world":
        from aircatch.experiments.bench_world import bench_world

        r = bench_world(seconds=args.seconds, render_seconds=args.render_seconds)
        if args.json:
            print(json.dumps(r, indent=2))
        else:
            lo, hi = r["physics_control_rtf_range"]
            print(f"physics + control, {r['uavs']} UAVs + target, {r['physics_rate_hz']:.0f} Hz physics: "
                  f"{r['physics_control_rtf']:.1f}x real time, median of {r['blocks']} blocks of "
                  f"{r['block_s']:g} s (blocks {lo:.0f}-{hi:.0f}x; {r['physics_control_rtf_cpu']:.1f}x of CPU time)")
            lo, hi = r["with_cameras_rtf_range"]
            print(f"with {r['cameras']} cameras at {r['resolution']} and {r['camera_rate_hz']:.0f} Hz: "
                  f"{r['with_cameras_rtf']:.2f}x real time (blocks {lo:.2f}-{hi:.2f}x; "
                  f"{r['with_cameras_rtf_cpu']:.2f}x of CPU time; {r['render_ms_per_frame']:.1f} ms per frame)")
        return 0
    if args.what == "mission":
        from aircatch.experiments.bench_mission import bench_mission

        r = bench_mission(args.scenario, list(range(args.first_seed, args.first_seed + args.trials)))
        if args.json:
            print(json.dumps(r, indent=2))
        else:
            print(f"{r['scenario']}, camera {r['camera']}, one process: mission code imported in {r['import_s']:.1f} s")
            for m in r["missions"]:
                print(f"  seed {m['seed']}: {m['sim_s']:.1f} s simulated in {m['wall_s']:.1f} s = {m['rtf']:.1f}x "
                      f"real time ({m['rtf_cpu']:.1f}x of CPU time; {m['cause']})")
            print(f"median {r['rtf_median']:.1f}x real time ({r['rtf_cpu_median']:.1f}x of CPU time)")
        return 0
    raise AircatchError(f"unknown benchmark {args.what!r}")


def _cmd_dataset(args: argparse.Namespace) -> int:
    from aircatch.config import load_scenario
    from aircatch.experiments.dataset import DATASET_VIEWS, POST_VIEWS, render_dataset
    from aircatch.sensors.image_degradation import AugmentSettings

    sc = load_scenario(args.scenario)
    cmd = (f"aircatch dataset render {args.scenario} --frames {args.frames} --out {args.out} "
           f"--seed {args.seed}" + (f" --camera {args.camera}" if args.camera else "")
           + (f" --format {args.format}" if args.format != "png" else ""))
    if args.no_augment:
        cmd += " --no-augment"
    if args.views != "around":
        cmd += f" --views {args.views}"
    r = render_dataset(sc, args.frames, args.out, seed=args.seed, camera=args.camera,
                       image_format=args.format, progress=not args.json, command=cmd,
                       settings=POST_VIEWS if args.views == "post" else DATASET_VIEWS,
                       augment=None if args.no_augment else AugmentSettings())
    if args.json:
        print(json.dumps(r.__dict__, indent=2))
    else:
        print(f"{r.out}: {r.n_frames} frames, {r.n_ball_boxes} ball, {r.n_drone_boxes} drone and "
              f"{r.n_decoy_boxes} decoy-ball boxes, {r.n_empty} frames without objects (see README.txt)")
    return 0


def _fmt(x: object, spec: str) -> str:
    return "n/a" if x is None else format(x, spec)


def _cmd_eval(args: argparse.Namespace) -> int:
    if args.what == "camera-model":
        return _eval_camera_model(args)
    if args.data is None:
        raise AircatchError(f"eval {args.what} needs --data (a YOLO folder)")
    if args.what == "ball":
        from aircatch.perception.ball_eval import evaluate_ball

        r = evaluate_ball(args.data)
    else:
        from aircatch.perception.drone_detector import DroneDetector, evaluate_drone

        r = evaluate_drone(args.data, DroneDetector(args.model) if args.model else None,
                           min_size_px=args.min_size)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    print(f"{args.what} detector on {r['data']}: {r['n_images']} images, {r['n_gt']} objects, "
          f"{r['n_pred']} detections")
    print(f"  precision {_fmt(r['precision'], '.3f')}  recall {_fmt(r['recall'], '.3f')}  "
          f"AP50 {_fmt(r['ap50'], '.3f')}  median centre error {_fmt(r['median_centre_error_px'], '.2f')} px")
    if args.what == "ball":
        print(f"  recall of balls >= {r['min_diameter_px']:g} px and >= {r['min_visible']:.0%} visible: "
              f"{_fmt(r['recall_min_size'], '.3f')} ({r['n_gt_min_size']} balls)")
        near = r["range_error_median_near"]
        print(f"  median range error {_fmt(r['range_error_median'] and 100 * r['range_error_median'], '.2f')} % "
              f"({r['n_range']} balls), within {r['near_m']:g} m {_fmt(near and 100 * near, '.2f')} % "
              f"({r['n_range_near']})")
        print(f"  frames with a false detection: {r['n_frames_with_false_positive']} of {r['n_images']} "
              f"({_fmt(r['false_positive_frame_rate'] and 100 * r['false_positive_frame_rate'], '.2f')} %); "
              f"decoy-ball detections set aside: {r['n_decoy_detections']}")
    if args.what == "drone":
        if r["min_size_px"] > 0:
            print(f"  drones under {r['min_size_px']:g} px (longer side) ignored, and detections that small "
                  "matching nothing")
        print("  AP50 by drone size (longer side): " + ", ".join(
            f"{b['min_px']:g}-{'' if b['max_px'] is None else format(b['max_px'], 'g')} px "
            f"{_fmt(b['ap'], '.3f')} ({b['n_gt']})" for b in r["ap_by_size"]))
    if r.get("n_corrupt_images"):
        print(f"  {r['n_corrupt_images']} corrupt images skipped")
    return 0


def _eval_camera_model(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from aircatch.experiments.camera_model_agreement import agree_kinds
    from aircatch.experiments.fit_camera_model import FitOptions

    opts = FitOptions(frames=args.frames, sequences=args.sequences, sequence_frames=args.sequence_frames,
                      drone_frames=args.drone_frames, seed=args.seed, scenario=args.scenario,
                      decoys=None if args.decoys == "none" else args.decoys)
    res = agree_kinds(_kinds(args.kind), opts, args.params, progress=not args.json)
    if args.json:
        print(json.dumps([{**asdict(a), "ok": a.ok} for a in res], indent=2))
        return 0
    for a in res:
        verdict = "agrees" if a.ok else "disagrees: " + "; ".join(a.problems)
        print(f"{a.kind}: model against pipeline on {a.n_frames} held-back frames (seed {args.seed}): {verdict}")
        print(f"  {'table':5s} {'d px':>11s} {'n':>5s} {'miss pipe':>9s} {'model':>6s} {'z':>5s}  "
              f"{'centre px pipe/model':>20s}  {'bias px pipe/model':>18s}  {'spread px pipe/model':>20s}")
        for b in a.bins:
            pm = (lambda x, y: f"{x:8.3f} /{y:8.3f}" if x is not None else f"{'-':>17s}")
            print(f"  {b.table:5s} {b.lo:5.1f}-{b.hi:5.1f} {b.n:5d} {b.miss_pipeline:9.3f} {b.miss_model:6.3f} "
                  f"{b.z:5.1f}  {pm(b.centre_pipeline, b.centre_model):>20s}  {pm(b.bias_pipeline, b.bias_model):>18s}  "
                  f"{pm(b.spread_pipeline, b.spread_model):>20s}" + ("  <-" if b.problems else ""))
        print(f"  miss rates: chi-square {a.chi2:.1f} over {a.dof} bins (p {a.p_value:.2f})")
        print(f"  balls touching a red object's image: {a.background_missed} of {a.background_n} missed, "
              f"{a.background_model:.1f} expected by the model")
        print(f"  false positives: {a.fp_pipeline} in the pipeline, {a.fp_model:.1f} expected by the model")
        print(f"  bursts: {a.burst_followed} frames after a miss, {a.burst_exits} ended the run (mean run "
              f"{_fmt(a.mean_run_pipeline, '.1f')} frames); the model expects {a.burst_exits_model:.1f} "
              f"({_fmt(a.mean_run_model, '.1f')} frames), z {a.burst_z:.1f}")
        print(f"  drone stage: the width rule and the drone detector agree on {a.drone_agree} of {a.drone_views} "
              f"views of the drone")
    return 0


def _kinds(arg: str) -> list:
    from aircatch.sensors.camera_kind import CameraKind

    return list(CameraKind) if arg == "all" else [CameraKind(arg)]


def _cmd_fit(args: argparse.Namespace) -> int:
    from aircatch.experiments.fit_camera_model import FitOptions, fit_kinds
    from aircatch.sensors.camera_model import DEFAULT_PARAMS_PATH

    opts = FitOptions(frames=args.frames, sequences=args.sequences, sequence_frames=args.sequence_frames,
                      drone_frames=args.drone_frames, seed=args.seed, scenario=args.scenario,
                      decoys=None if args.decoys == "none" else args.decoys)
    out = Path(args.out) if args.out else DEFAULT_PARAMS_PATH
    r = fit_kinds(_kinds(args.kind), opts, out, progress=not args.json)
    if args.json:
        print(json.dumps({k: p.to_dict() for k, p in r.params.items()}, indent=2))
        return 0
    d = r.drone_stage
    print(f"camera model fitted ({opts.command(_kinds(args.kind))}): written to {out}")
    print(f"  drone stage: the drone detector finds the target drone from {d.min_width_px:.1f} px wide "
          f"(recall {d.recall_below:.2f} below, {d.recall_above:.2f} above; {d.n_views} views, "
          f"{r.wall_s['drone_stage']:.0f} s)")
    for kind, p in r.params.items():
        b = p.fit.get("burst", {})
        ci = b.get("pooled_ci95_by_sequence")
        print(f"  {kind} ({p.fit['camera']}, {p.fit['distance_m'][0]:g}-{p.fit['distance_m'][1]:g} m, "
              f"{r.wall_s[kind]:.0f} s): burst of misses {_fmt(p.burst_frames, '.1f')} frames pooled over "
              f"{', '.join(b.get('pooled_over', []))}"
              + (f" (95 % {ci[0]:.1f}-{ci[1]:.1f})" if ci else "")
              + f"; its own sequences: {_fmt(b.get('own_mean_frames'), '.1f')} frames, "
              f"{b.get('exits', 0)} ends of {b.get('missed_frames_followed', 0)} missed frames"
              + (f"\n    note: {b['why']}" if "why" in b else ""))
        print(f"    {'d px':>13s} {'n':>5s} {'miss':>6s} {'sigma_c':>8s} {'bias_d':>7s} {'sigma_d':>8s}   cut: "
              f"{'n':>4s} {'miss':>6s}")
        t, c = p.full, p.cut
        for k in range(len(p.bins_px) - 1):
            print(f"    {p.bins_px[k]:6.1f}-{p.bins_px[k + 1]:6.1f} {t.n[k]:5d} {t.miss_prob[k]:6.3f} "
                  f"{t.centre_sigma_px[k]:8.3f} {t.diameter_bias_px[k]:7.3f} {t.diameter_sigma_px[k]:8.3f}   "
                  f"     {c.n[k]:4d} {c.miss_prob[k]:6.3f}")
        fp = p.false_positives
        objs = ", ".join(f"{k} up to {max(o.prob):.3f} per frame in view" for k, o in p.objects.items())
        print(f"    false positives: {fp.rate_per_frame:.4f} per frame elsewhere ({fp.n} in the fit); "
              f"on objects: {objs or 'none in view'}")
        print(f"    balls touching a red object's image: {p.background_miss_prob:.3f} more misses "
              f"({p.background_n} in the fit)")
    return 0


def _cmd_sitl(args: argparse.Namespace) -> int:
    import logging

    from aircatch.config import load_scenario
    from aircatch.experiments.sitl import run_sitl
    from aircatch.vehicle.copter_endpoint import SitlOptions
    from aircatch.mission.udp_comms import parse_address
    from aircatch.vehicle.mavlink_config import ArmServoConfig

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    sc = load_scenario(args.scenario, seed=args.seed)
    arm = ArmServoConfig()
    if args.arm_servo:
        try:
            ch, lo, hi = (int(x) for x in args.arm_servo.split(","))
            arm = ArmServoConfig(channel=ch, pwm_retracted=lo, pwm_extended=hi)
        except ValueError:
            raise AircatchError(f"--arm-servo is CHANNEL,PWM_RETRACTED,PWM_EXTENDED, got {args.arm_servo!r}") from None
    opts = SitlOptions(base_port=args.base_port, camera_base_port=args.camera_base_port, host=args.host,
                       speedup=args.speedup, camera_mode=args.camera, outs=tuple(parse_address(o) for o in args.out),
                       arm_servo=arm, wait_clients=args.wait_clients)
    ardupilot = None
    if args.autopilot == "ardupilot":
        import tempfile
        from pathlib import Path

        from aircatch.experiments.ardupilot_sitl import ArdupilotOptions, find_arducopter

        workdir = Path(args.ardupilot_dir) if args.ardupilot_dir else Path(tempfile.mkdtemp(prefix="aircatch-ardupilot-"))
        ardupilot = ArdupilotOptions(binary=find_arducopter(args.arducopter), workdir=workdir,
                                     instance_base=args.ardupilot_instance, sim_port_base=args.ardupilot_json_port)
    result = run_sitl(sc, opts, args.duration or sc.sim.duration_s, ardupilot=ardupilot)
    d = result.to_dict()
    if args.json:
        print(json.dumps(d, indent=2))
    else:
        caught = [n for n, v in result.ball_in_basket.items() if v]
        print(f"{sc.name}: {result.duration_s:.1f} s simulated in {result.wall_s:.1f} s; ball "
              + (f"in the basket of {', '.join(caught)}" if caught else
                 "still attached" if result.ball_attached else "released, not caught"))
    return 0


def _cmd_fly(args: argparse.Namespace) -> int:
    import logging

    from aircatch.config.loader import with_changes
    from aircatch.config.models import Role
    from aircatch.onboard.runner import OnboardRunner
    from aircatch.vehicle.mavlink_config import load_fly_config

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s: %(message)s")
    cfg = load_fly_config(args.config)
    if args.scenario:
        cfg = with_changes(cfg, scenario=args.scenario)
    if args.uav:
        cfg = with_changes(cfg, uav=args.uav)
    runner = OnboardRunner(cfg, Role(args.role), connect=args.connect, cameras=args.camera or [],
                           dry_run=args.dry_run)
    result = runner.run()
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        print(f"{result.uav} ({result.role}{', dry run' if result.dry_run else ''}): {result.outcome}, "
              f"mission state {result.mission_state or '-'}, {result.duration_s:.1f} s"
              + (f"; error: {result.error}" if result.error else ""))
        for t, s in result.safety_events:
            print(f"  safety {t:8.2f} s  {s}")
    if result.error:
        raise AircatchError(result.error)
    return 0 if result.ok else 1


def _cmd_abort(args: argparse.Namespace) -> int:
    from aircatch.mission.udp_comms import ABORT_TIMEOUT_S, parse_address, send_abort
    from aircatch.vehicle.mavlink_config import load_fly_config

    cfg = load_fly_config(args.config)
    timeout = ABORT_TIMEOUT_S if args.timeout is None else args.timeout
    if not (0 < timeout < math.inf):
        raise AircatchError(f"--timeout must be a positive number of seconds, got {args.timeout}")
    peers = [parse_address(p) for p in (args.peer or cfg.comms.peers)]
    if not peers:
        raise AircatchError("no peers: give --peer HOST:PORT or a config with comms.peers")
    keyring = cfg.comms.keyring()
    confirmed = send_abort(peers, cfg.comms.identity(args.name), keyring, args.reason,
                           bind=parse_address(args.bind), timeout_s=timeout, max_age_s=cfg.comms.max_age_s)
    missing = [n for n in keyring.uavs() if n not in confirmed]
    for n in keyring.uavs():
        print(f"  {n}: " + (f"confirmed ({confirmed[n]})" if n in confirmed else "NOT confirmed"))
    if missing:
        print(f"abort NOT confirmed by {', '.join(missing)} within {timeout:g} s (wrong key, not "
              "listening, or not listing this operator): abort them by other means", file=sys.stderr)
        return 1
    print(f"abort confirmed by all {len(confirmed)} UAV(s)")
    return 0


def _cmd_loop_campaign(args: argparse.Namespace) -> int:
    from pathlib import Path

    from aircatch.config import load_scenario
    from aircatch.experiments.ardupilot_sitl import find_arducopter
    from aircatch.experiments.loop_campaign import loop_campaign
    from aircatch.experiments.run_outputs import run_folder

    import signal

    # A SIGTERM unwinds like Ctrl-C, so that each run's processes are stopped on the way out.
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    sc = load_scenario(args.scenario)
    binary = find_arducopter(args.arducopter) if args.autopilot == "ardupilot" else None
    out = Path(args.out) if args.out else run_folder(f"loop_{sc.name}_{args.autopilot}")
    camp = loop_campaign(sc, args.runs, args.autopilot, args.speedup, out, args.base_port,
                         first_seed=args.first_seed, arducopter=binary, instance=args.ardupilot_instance,
                         progress=lambda s: print(s, flush=True))
    print(camp.summary())
    print(f"results: {out / 'loop_campaign.json'}")
    return 0


def _cmd_keygen(args: argparse.Namespace) -> int:
    from aircatch.mission.comms_keys import write_key_pair

    path, public = write_key_pair(args.out, args.name)
    print(f"private key: {path} (keep it on {args.name}'s computer only: comms.key_file)")
    print(f"public key, for the others' comms.senders:\n  {args.name}: {{role: ROLE, public_key: \"{public}\"}}")
    return 0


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
    _add_backend_args(s)
    s.set_defaults(func=_cmd_campaign)

    s = sub.add_parser("sensitivity", help="success against velocity error, attitude error, camera latency, wind")
    s.add_argument("scenario")
    s.add_argument("--trials", type=int, default=100, help="model-mode trials per cell (default 100)")
    s.add_argument("--workers", type=int, default=1)
    s.add_argument("--row", action="append", default=None,
                   choices=["velocity error", "attitude error", "camera latency", "mean wind"],
                   help="sweep only this condition (repeatable; default all four)")
    s.add_argument("--out", default=None)
    _add_backend_args(s)
    s.set_defaults(func=_cmd_sensitivity)

    s = sub.add_parser("sweep", help="campaigns over a grid or random draws of scenario fields; a Parquet table")
    s.add_argument("scenario")
    s.add_argument("--param", action="append", metavar="PATH=VALUES",
                   help="a dotted field path and its values: V1,V2,... or LO:HI with --draws (repeatable)")
    s.add_argument("--trials", type=int, default=20, help="seeded trials per point (default 20)")
    s.add_argument("--draws", type=int, default=None, help="random points instead of the grid")
    s.add_argument("--draw-seed", type=int, default=0, help="seed of the random points")
    s.add_argument("--workers", type=int, default=1)
    s.add_argument("--camera", choices=["render", "model"], default="model")
    s.add_argument("--out", default=None, help="folder; an interrupted sweep's folder resumes it")
    _add_backend_args(s)
    s.set_defaults(func=_cmd_sweep)

    s = sub.add_parser("reproduce", help="the paper's three experiments as campaigns, with a report")
    s.add_argument("--trials", type=int, default=200)
    s.add_argument("--render-trials", type=int, default=10)
    s.add_argument("--ablation-trials", type=int, default=None,
                   help="trials of each collaborative_far campaign (default: --trials)")
    s.add_argument("--workers", type=int, default=1)
    s.add_argument("--out", default="runs/reproduce")
    s.set_defaults(func=_cmd_reproduce)

    s = sub.add_parser("report", help="a static HTML page of a campaign, sweep or reproduce folder, with the "
                                      "failed trials' conditions, replay commands, plots and videos")
    s.add_argument("dir", help="the folder `aircatch campaign`, `sweep` or `reproduce` wrote")
    s.add_argument("--out", default=None, help="folder for index.html and its files (default DIR/report)")
    s.add_argument("--replay", type=int, default=None, metavar="N",
                   help="failed trials of each campaign or sweep to replay for their plots, each cause in turn "
                        "(default: results_page.DEFAULT_REPLAYS, 5; replays already in the folder are kept)")
    s.add_argument("--videos", type=int, default=0, metavar="N",
                   help="of those, how many also render their video (default 0: the page gives the command)")
    s.add_argument("--workers", type=int, default=1, help="processes for the replays")
    s.add_argument("--scenario", action="append", default=None, metavar="FILE",
                   help="the scenario file a campaign flew, where its name is no packaged scenario (repeatable)")
    s.add_argument("--replay-render", action="store_true",
                   help="replay rendered-camera campaigns' trials too (minutes each)")
    s.set_defaults(func=_cmd_report)

    s = sub.add_parser("dataset", help="synthetic labelled data sets")
    s.add_argument("action", choices=["render"])
    s.add_argument("scenario", help="packaged scenario name or YAML file (its world and camera)")
    s.add_argument("--frames", type=int, required=True, help="number of frames")
    s.add_argument("--out", required=True, help="folder to create (images/, labels/, README.txt)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--camera", default=None, help="UAV camera to render (default: the first)")
    s.add_argument("--format", choices=["png", "jpg"], default="png")
    s.add_argument("--views", choices=["around", "post"], default="around",
                   help="around: camera 2-40 m from the ball or drone, any bearing (default); "
                        "post: from near the camera UAV's start at its hold altitude, facing the target")
    s.add_argument("--no-augment", action="store_true",
                   help="frames as rendered (no blur or noise), as the rendered camera sees them")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=_cmd_dataset)

    s = sub.add_parser("eval", help="detector figures on a labelled YOLO folder; the camera model against the "
                                    "pipeline on held-back renders")
    s.add_argument("what", choices=["ball", "drone", "camera-model"])
    s.add_argument("--data", default=None, help="ball, drone: YOLO folder (e.g. from `aircatch dataset render`)")
    s.add_argument("--model", default=None, help="drone detector ONNX file (default: the packaged one)")
    s.add_argument("--min-size", type=float, default=0.0, metavar="PX",
                   help="drone: ignore drones whose box is under PX on its longer side (neither required nor "
                        "penalised; COCO's size-range rule); default 0, every box counts")
    s.add_argument("--json", action="store_true")
    g = s.add_argument_group("camera-model (held-back renders, as `aircatch fit camera-model` renders them)")
    g.add_argument("--kind", choices=["all", "body", "end_effector", "tracker"], default="all")
    g.add_argument("--frames", type=int, default=1000, help="views per kind (default 1000)")
    g.add_argument("--sequences", type=int, default=20, help="sequences per kind (default 20)")
    g.add_argument("--sequence-frames", type=int, default=45, help="frames per sequence (default 45)")
    g.add_argument("--drone-frames", type=int, default=400, help="views of the drone (default 400)")
    g.add_argument("--seed", type=int, default=1001, help="must differ from the fit's (default 1001)")
    g.add_argument("--params", default=None, help="parameter file (default: the packaged one)")
    g.add_argument("--scenario", default="collaborative")
    g.add_argument("--decoys", default="decoys")
    s.set_defaults(func=_cmd_eval)

    s = sub.add_parser("fit", help="fit models to the real pipeline")
    s.add_argument("what", choices=["camera-model"])
    s.add_argument("--kind", choices=["all", "body", "end_effector", "tracker"], default="all",
                   help="camera kind to fit (default all); the file's other sets are kept")
    s.add_argument("--frames", type=int, default=3000, help="rendered views per kind (default 3000)")
    s.add_argument("--sequences", type=int, default=40,
                   help="sequences of consecutive frames per kind, for the burst length of misses (default 40)")
    s.add_argument("--sequence-frames", type=int, default=45, help="frames per sequence, at 30 Hz (default 45)")
    s.add_argument("--drone-frames", type=int, default=800,
                   help="views of the target drone for the drone stage's width (default 800)")
    s.add_argument("--out", default=None, help="JSON file (default: the packaged parameters)")
    s.add_argument("--scenario", default="collaborative",
                   help="world to render (default: collaborative, which has all three kinds of camera)")
    s.add_argument("--decoys", default="decoys",
                   help="scenario whose static objects are added to the world (default decoys; none: no decoys)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=_cmd_fit)

    s = sub.add_parser("bench", help="benchmarks that print figures")
    s.add_argument("what", choices=["world", "perception", "mission"])
    s.add_argument("--frames", type=int, default=300, help="frames to time (perception)")
    s.add_argument("--scenario", default="static", help="scenario to fly (mission; default static)")
    s.add_argument("--trials", type=int, default=3, help="missions to fly one after another (mission)")
    s.add_argument("--first-seed", type=int, default=0, help="seed of the first mission (mission)")
    s.add_argument("--seconds", type=float, default=120.0, help="simulated seconds to time (world)")
    s.add_argument("--render-seconds", type=float, default=10.0,
                   help="simulated seconds to time with the cameras rendering")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=_cmd_bench)

    s = sub.add_parser("sitl", help="the simulated world in real time, each UAV a MAVLink (ArduCopter) endpoint")
    s.add_argument("scenario")
    s.add_argument("--base-port", type=int, default=14550, help="UAV i listens on udp BASE+i (default 14550)")
    s.add_argument("--camera-base-port", type=int, default=None,
                   help="UAV i's camera feed on udp CAMBASE+i (default BASE+100)")
    s.add_argument("--host", default="127.0.0.1", help="address to listen on (default loopback)")
    s.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second")
    s.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    s.add_argument("--seed", type=int, default=None)
    s.add_argument("--camera", choices=["model", "render", "none"], default="model",
                   help="camera feed: model detections, rendered JPEG frames, or none")
    s.add_argument("--out", action="append", default=[], metavar="HOST:PORT",
                   help="also send every UAV's telemetry here (a ground station's port); repeatable")
    s.add_argument("--arm-servo", default=None, metavar="CH,PWM_IN,PWM_OUT",
                   help="servo output driving the arm (default 9,1100,1900)")
    s.add_argument("--wait-clients", action="store_true",
                   help="start the clock when every grabber and tracker has a MAVLink client")
    s.add_argument("--autopilot", choices=["sim", "ardupilot"], default="sim",
                   help="sim: the fast simulated autopilot (default); ardupilot: one ArduCopter SITL "
                        "process per grabber and tracker, flying this world through its JSON interface")
    s.add_argument("--arducopter", default=None, metavar="PATH",
                   help="the arducopter SITL binary or its folder (default $AIRCATCH_ARDUPILOT_SITL, or on PATH)")
    s.add_argument("--ardupilot-instance", type=int, default=0, metavar="N",
                   help="first SITL instance: UAV i's SERIAL0 is TCP 5760 + 10 (N + i) (default 0)")
    s.add_argument("--ardupilot-json-port", type=int, default=9002, metavar="PORT",
                   help="UAV i's JSON physics link on udp PORT + i (default 9002)")
    s.add_argument("--ardupilot-dir", default=None, metavar="DIR",
                   help="folder for the instances' parameters, eeprom and logs (default a new temporary one)")
    s.add_argument("--json", action="store_true")
    s.add_argument("-v", "--verbose", action="store_true")
    s.set_defaults(func=_cmd_sitl)

    s = sub.add_parser("fly", help="run one UAV's onboard agent in real time (MAVLink vehicle, cameras, UDP comms)")
    s.add_argument("--role", choices=["grabber", "tracker"], required=True)
    s.add_argument("--connect", default=None, help="pymavlink connection string (default: the config's)")
    s.add_argument("--camera", action="append", default=None, metavar="[NAME=]SOURCE",
                   help="V4L2 device, video file or sitl:HOST:PORT; repeatable, NAME= picks the camera")
    s.add_argument("--config", default=None, help="fly config YAML (see docs/flying.md)")
    s.add_argument("--scenario", default=None, help="override the config's scenario")
    s.add_argument("--uav", default=None, help="override the config's UAV name")
    s.add_argument("--dry-run", action="store_true", help="perception and guidance only; print the commands")
    s.add_argument("--json", action="store_true")
    s.add_argument("-v", "--verbose", action="store_true")
    s.set_defaults(func=_cmd_fly)

    s = sub.add_parser("abort", help="send a signed operator abort to the UAVs and wait for each to confirm it")
    s.add_argument("--config", default=None, help="config holding the operator's comms.key, comms.peers and comms.senders")
    s.add_argument("--peer", action="append", default=None, metavar="HOST:PORT")
    s.add_argument("--reason", default="operator abort")
    s.add_argument("--bind", default="0.0.0.0:0", help="local address to send from (default any)")
    s.add_argument("--name", default="operator", help="the operator's name in the UAVs' comms.senders")
    s.add_argument("--timeout", type=float, default=None,
                   help="seconds to wait for every UAV's acknowledgement (default: udp_comms.ABORT_TIMEOUT_S, 3)")
    s.set_defaults(func=_cmd_abort)

    s = sub.add_parser("keygen", help="make a comms key pair (Ed25519) for one UAV or operator")
    s.add_argument("name", help="the UAV's (or operator's) name")
    s.add_argument("--out", required=True, help="folder for NAME.key (private) and NAME.pub")
    s.set_defaults(func=_cmd_keygen)

    s = sub.add_parser("loop-campaign",
                       help="seeded runs flown by `aircatch fly` processes against `aircatch sitl`, with the "
                            "simulated autopilot or ArduPilot's in the loop")
    s.add_argument("scenario")
    s.add_argument("--autopilot", choices=["sim", "ardupilot"], default="sim")
    s.add_argument("--runs", type=int, default=10)
    s.add_argument("--first-seed", type=int, default=0)
    s.add_argument("--speedup", type=float, default=1.0,
                   help="simulated seconds per wall second for every process (ArduPilot with two UAVs keeps "
                        "about 1x on two cores)")
    s.add_argument("--base-port", type=int, default=16550, help="UDP ports BASE .. BASE+309 (default 16550)")
    s.add_argument("--arducopter", default=None, metavar="PATH",
                   help="the arducopter SITL binary or its folder (default $AIRCATCH_ARDUPILOT_SITL, or on PATH)")
    s.add_argument("--ardupilot-instance", type=int, default=0, metavar="N",
                   help="first SITL instance (its SERIAL0 on TCP 5760 + 10 N)")
    s.add_argument("--out", default=None, help="folder for each run's files (default runs/loop_SCENARIO_AUTOPILOT)")
    s.set_defaults(func=_cmd_loop_campaign)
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
