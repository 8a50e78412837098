"""CLI: ``record-scenario``, ``recording info``, ``recording recover``, ``recording replay`` and ``bench recording``."""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections import Counter
from pathlib import Path

import cv2
import numpy as np

from go2_safety.cli_args import count, prepare_out_dir, prepare_out_file, print_result, real, seed
from go2_safety.config import Config, load_config
from go2_safety.errors import InputError
from go2_safety.experiment.cli import _config as experiment_config
from go2_safety.experiment.pipeline import CONTROLLERS
from go2_safety.liveview.bench import bench_liveview
from go2_safety.recording.reader import RecordingReader
from go2_safety.recording.recover import recover
from go2_safety.recording.ros2_export import export_ros2
from go2_safety.recording.scenario_recording import record_scenario
from go2_safety.recording.writer import Recorder
from go2_safety.scene import OverheadCamera, ScenarioConfig, SceneRenderer, World, load_scenario


#: Latest log time a recording can hold: MCAP stamps are uint64 ns [s].
MAX_LOG_TIME_S = (2**64 - 1) * 1e-9
#: Most frames ``record-scenario`` renders (duration * fps) [-].
MAX_FRAMES = 60_000


def register(reg) -> None:
    p = reg.command("record-scenario", "render the dodgeball scenario into an MCAP recording", _record)
    p.add_argument("--seed", type=seed, default=None, help="randomise foot speed, ramp heading and launch offset with this seed")
    p.add_argument("--scenario", default=None, help="scenario YAML (default: the built-in dodgeball scenario)")
    p.add_argument("--config", default=None, help="main config YAML for the camera and chunking (default: built-in)")
    p.add_argument("--out", required=True, help="output .mcap file")
    p.add_argument("--duration", type=real(0.0, 600.0, lo_open=True, unit="s"), default=3.0, help="(0, 600] [s]")
    p.add_argument("--fps", type=real(1.0, 1000.0, unit="1/s"), default=None, help="frame rate [1/s] (default: camera.fps)")
    p.add_argument("--jpeg-quality", type=count(10, 100), default=None, help="[10-100] (default: camera.jpeg_quality)")

    p = reg.group_command("recording", "info", "list the channels of a recording (and what a damaged file lost)", _info)
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = reg.group_command("recording", "recover",
                          "rewrite the intact part of a damaged or killed recording as an indexed MCAP", _recover)
    p.add_argument("input", metavar="IN", help="the damaged .mcap")
    p.add_argument("output", metavar="OUT", help="the recovered .mcap to write")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = reg.group_command("recording", "export", "write a recording as a ROS 2 bag (rosbag2, MCAP storage)", _export)
    p.add_argument("input", metavar="IN", help="the recording (.mcap)")
    p.add_argument("--ros2", required=True, metavar="OUT", help="rosbag2 folder to create")
    p.add_argument("--h-free", type=real(0.0, 100.0, lo_open=True, unit="m"), default=0.5,
                   help="h [m] at which /safety/h_grid reads free (0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")

    p = reg.group_command("recording", "replay", "read a recording through, optionally paced in real time", _replay)
    p.add_argument("file")
    p.add_argument("--topics", nargs="*", default=None, help="only these topics")
    p.add_argument("--start", type=real(0.0, MAX_LOG_TIME_S, unit="s"), default=None, help="first log time [s]")
    p.add_argument("--end", type=real(0.0, MAX_LOG_TIME_S, unit="s"), default=None, help="stop before this log time [s]")
    p.add_argument("--realtime", action="store_true", help="pace messages at their recorded rate")
    p.add_argument("--speed", type=real(0.0, 1000.0, lo_open=True), default=1.0, help="pacing factor with --realtime (0, 1000] [-]")
    p.add_argument("--no-recover", action="store_true", help="fail on a truncated file instead of reading its intact part")

    p = reg.bench("recording", "record and replay throughput of 640x480 JPEG frames", _bench)
    p.add_argument("--frames", type=count(1, 6000), default=600, help="frames to record and replay, 1-6000 [-]")

    p = reg.bench("liveview", "the loop's frame -> command latency with the Foxglove live view off and on", _bench_live)
    p.add_argument("--recording", default="data/recordings/dodgeball_seed0.mcap")
    p.add_argument("--config", default=None, help="config YAML (default: configs/sim.yaml)")
    p.add_argument("--controller", default="mpc-dcbf")
    p.add_argument("--passes", type=count(2, 100), default=8,
                   help="timed passes over the recording after one warm-up pass, alternately without and with a "
                        "subscribed client (a multiple of 4 balances the on/off phases) [-]")
    p.add_argument("--block", type=count(1, 10_000), default=15, help="frames between turning the live view on and off [-]")
    p.add_argument("--no-record", action="store_true",
                   help="no MCAP file: only the subscribed channels are built, for the live view alone")
    p.add_argument("--build-without-file", choices=("loop", "publisher"), default=None,
                   help="with --no-record: build on the loop thread after the command, or on the live view's "
                        "publisher thread (default: the config's liveview.build_without_file)")


def _config(path: str | None) -> Config:
    return load_config(path) if path else Config()


def _record(args: argparse.Namespace) -> int:
    cfg = _config(args.config)
    fps = args.fps or cfg.camera.fps
    if args.duration * fps > MAX_FRAMES:
        raise InputError(f"--duration {args.duration} s at {fps} fps is {args.duration * fps:.0f} frames, more than "
                         f"{MAX_FRAMES}: shorten the recording")
    prepare_out_file(args.out, (".mcap",))
    sc = load_scenario(args.scenario) if args.scenario else ScenarioConfig()
    if args.seed is not None:
        sc = sc.sample(args.seed)
    counts = record_scenario(sc, args.out, cfg.camera, duration=args.duration, fps=fps,
                             jpeg_quality=args.jpeg_quality, chunk_size=cfg.recording.chunk_size, seed=args.seed)
    size = Path(args.out).stat().st_size
    print(f"wrote {args.out} ({size / 1e6:.2f} MB): foot speed {sc.foot_speed:.2f} m/s, "
          f"heading {sc.ramp.heading:.3f} rad, offset {sc.launch_offset:+.3f} m; {counts}")
    return 0


def _info(args: argparse.Namespace) -> int:
    reader = RecordingReader(args.file)
    chans = reader.channels()
    damaged = reader.check_chunks()
    out = {
        "file": args.file,
        "bytes": reader.size,
        "summary": reader.summary is not None,
        "channels": {t: {"schema": c.schema_name, "encoding": c.encoding, "messages": c.count} for t, c in chans.items()},
        "recovery": None if reader.report is None else str(reader.report),
        "damaged_chunks": [{"offset": d.offset, "length": d.length, "start_s": d.start_time, "end_s": d.end_time,
                            "topics": list(d.topics), "messages": d.messages, "error": d.error} for d in damaged],
    }
    if reader.summary is not None and reader.summary.statistics is not None:
        st = reader.summary.statistics
        out["start_s"], out["end_s"] = st.message_start_time * 1e-9, st.message_end_time * 1e-9
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{args.file}: {reader.size} bytes, summary {'present' if out['summary'] else 'MISSING'}")
        for t, c in out["channels"].items():
            print(f"  {t:28s} {c['schema']:30s} {c['encoding']:9s} {c['messages']}")
        if out["recovery"]:
            print(out["recovery"])
        if damaged:
            lost = sum(d.messages or 0 for d in damaged)
            print(f"DAMAGED: {len(damaged)} chunk(s) cannot be read (replay skips them"
                  f"{f', {lost} messages lost' if lost else ''}):")
            for d in damaged:
                print(f"  {d}")
        else:
            print("chunks: all intact (CRC checked)")
    return 0


def _recover(args: argparse.Namespace) -> int:
    RecordingReader(args.input)  # a missing or non-MCAP input is named first
    prepare_out_file(args.output, (".mcap",), "OUT")
    result = recover(args.input, args.output)
    print(json.dumps(result.to_dict()) if args.json else str(result))
    return 0


def _export(args: argparse.Namespace) -> int:
    RecordingReader(args.input)  # a missing or non-MCAP input is named first
    out = Path(args.ros2)
    if out.exists():
        raise InputError(f"--ros2 {out} exists; a rosbag2 is written into a new folder (remove it or pick another name)")
    prepare_out_dir(out.parent, "--ros2")
    counts = export_ros2(args.input, args.ros2, h_free=args.h_free)
    if args.json:
        print(json.dumps({"out": args.ros2, "messages": counts}))
    else:
        for topic, n in counts.items():
            print(f"{topic:>26}: {n}")
        print(f"wrote the rosbag2 folder {args.ros2} (ros2 bag play {args.ros2})")
    return 0


def _replay(args: argparse.Namespace) -> int:
    reader = RecordingReader(args.file, recover=not args.no_recover)
    counts: Counter[str] = Counter()
    first = last = None
    t0 = time.perf_counter()
    for msg in reader.messages(args.topics, args.start, args.end, args.realtime, args.speed):
        counts[msg.topic] += 1
        first = msg.stamp if first is None else first
        last = msg.stamp
    wall = time.perf_counter() - t0
    span = 0.0 if first is None else last - first
    print(f"replayed {sum(counts.values())} messages over {span:.3f} s of log time in {wall:.3f} s: {dict(counts)}")
    if reader.report is not None:
        print(reader.report)
    for d in reader.damaged:
        print(f"skipped {d}")
    return 0


def _best(fn, repeats: int = 3) -> float:
    """Shortest wall time of ``repeats`` runs of fn() [s] (the machine is shared: the best run is the least disturbed)."""
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _bench_live(args: argparse.Namespace) -> int:
    if args.controller not in CONTROLLERS:
        raise InputError(f"--controller must be one of {', '.join(CONTROLLERS)}, got {args.controller!r}")
    res = bench_liveview(experiment_config(args.config), args.recording, args.controller, args.passes,
                         args.block, record=not args.no_record, build=args.build_without_file)
    print(json.dumps(res) if args.json else json.dumps(res, indent=2))
    return 0


def _bench(args: argparse.Namespace) -> int:
    cfg = Config()
    sc = ScenarioConfig()
    renderer = SceneRenderer(sc, OverheadCamera.from_config(cfg.camera), cfg.camera.jpeg_quality)
    dt = 1.0 / cfg.camera.fps
    states = []
    world = World(sc)
    for _ in range(120):  # the ball's first 2 s: held, on the ramp, rolling
        states.append(world.step(dt))
    frames = [renderer.render(s) for s in states]
    render_s = _best(lambda: [renderer.render(s) for s in states])
    jpegs = [frames[k % len(frames)].jpeg for k in range(args.frames)]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"

        def record() -> None:
            with Recorder(path, chunk_size=cfg.recording.chunk_size) as rec:
                for k, jpeg in enumerate(jpegs):
                    rec.write_image("/camera/image", k * dt, jpeg)

        record_s = _best(record)
        reader = RecordingReader(path)
        n = sum(1 for _ in reader.messages("/camera/image"))
        replay_s = _best(lambda: sum(1 for _ in reader.messages("/camera/image")))
        decode_s = _best(lambda: sum(1 for _ in reader.images("/camera/image")))
        size = path.stat().st_size
    fps = cfg.camera.fps
    res = {
        "bench": "recording",
        "frames": args.frames,
        "image": f"{cfg.camera.width}x{cfg.camera.height} jpeg q{cfg.camera.jpeg_quality}",
        "mean_jpeg_kb": round(float(np.mean([len(j) for j in jpegs])) / 1e3, 1),
        "file_mb": round(size / 1e6, 2),
        "render_ms_per_frame_incl_jpeg": round(render_s / len(states) * 1e3, 2),
        "record_fps": round(n / record_s, 1),
        "replay_read_fps": round(n / replay_s, 1),
        "replay_read_x_realtime_60fps": round(n / replay_s / fps, 1),
        "replay_read_decode_jpeg_fps": round(n / decode_s, 1),
        "replay_read_decode_x_realtime_60fps": round(n / decode_s / fps, 1),
        "target_replay_x_realtime": 10.0,
        "timing": "best of 3 runs",
        "opencv_threads": cv2.getNumThreads(),
    }
    print_result(res, args.json, "{k:36s} {v}")
    return 0
