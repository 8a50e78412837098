"""``go2-safety bench liveview``: the control loop's frame -> command latency with the live view off and on.

The loop is the replay loop on the shipped recording, paced at the camera rate (as frames
arrive live): per frame the pipeline runs (perception, h, planner: frame -> command) and the
annotated recorder writes the frame's channels to an MCAP file. With the live view on, the
recorder also feeds a :class:`LiveView`, and a Foxglove protocol client
(:class:`go2_safety.liveview.client.SubscribeAll`) is subscribed to every channel, so the
server really serialises and sends everything (without a subscriber the SDK drops messages
at once). After one warm-up pass, each pass turns the live view on and off in blocks of
``block`` frames (0.25 s at 60 fps), so the slow load drifts of a shared machine hit both
modes equally, with the phase swapped every pass, so every frame of the recording is
measured as often with the view on as off (use an even number of passes). Keys: ``off`` / ``on`` (median and p99 of frame -> command and of the whole
loop iteration incl. recording [ms]), ``median_difference_ms`` (on - off, frame ->
command), per-pass differences, the loop thread's own CPU time per frame (robust to a loaded
machine: it does not count waiting for a core), the publisher thread's CPU time per frame
with the view on (the time it could hold the GIL), what the client received and what the
publisher dropped.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from bridge.transport import free_port
from go2_safety.config import Config
from go2_safety.errors import InputError


class _Gate:
    """Passes channel advertisements always and messages only while ``on``."""

    def __init__(self, view) -> None:
        self.view = view
        self.on = False

    def advertise(self, spec) -> None:
        self.view.advertise(spec)

    def offer(self, topic: str, data: bytes) -> None:
        if self.on:
            self.view.offer(topic, data)


def _one_pass(cfg: Config, msgs, controller: str, out: Path, live, fps: float, block: int,
              first_on: bool = True) -> dict[str, tuple[list[float], list[float]]]:
    """One paced pass; with ``live`` the view is turned on and off in turns of ``block`` frames
    (on first when ``first_on``). Returns mode -> (frame -> command [ms], loop iteration [ms])."""
    from go2_safety.experiment.annotations import AnnotatedRecorder
    from go2_safety.experiment.pipeline import Pipeline
    from go2_safety.experiment.replay import POSE_TOPIC, _image_payload, _jpeg_or_none
    from go2_safety.recording import pose_to_xyyaw

    pipeline = Pipeline(cfg, controller)
    pose = tuple(float(v) for v in cfg.arena.goal) + (0.0,)
    res: dict[str, tuple[list[float], list[float], list[float]]] = {"off": ([], [], []), "on": ([], [], [])}
    period = 1.0 / fps
    n = 0
    gate = None if live is None else _Gate(live)
    with AnnotatedRecorder(out, cfg, controller, {"bench": "liveview"}, live=gate) as rec:
        t_next = time.monotonic()
        for msg in msgs:
            if msg.topic == POSE_TOPIC:
                pose = pose_to_xyyaw(msg.message)
                continue
            mode = "on" if gate is not None and ((n // block) % 2 == 0) == first_on else "off"
            if gate is not None:
                gate.on = mode == "on"
            n += 1
            t_next += period
            delay = t_next - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            w0, c0 = time.perf_counter(), time.thread_time()
            cmd = pipeline.step(msg.stamp, _image_payload(msg), pose)
            w1, c1 = time.perf_counter(), time.thread_time()
            rec.frame(msg.stamp, _jpeg_or_none(msg), pose, cmd, pipeline)
            w2 = time.perf_counter()
            res[mode][0].append((w1 - w0) * 1e3)
            res[mode][1].append((w2 - w0) * 1e3)
            res[mode][2].append((c1 - c0) * 1e3)
    return res


def _stats(step: list[float], loop: list[float], cpu: list[float]) -> dict:
    s, lp = np.asarray(step), np.asarray(loop)
    return {"frames": int(s.size), "frame_to_command_median_ms": round(float(np.median(s)), 3),
            "frame_to_command_loop_thread_cpu_median_ms": round(float(np.median(cpu)), 3),
            "frame_to_command_p99_ms": round(float(np.percentile(s, 99)), 3),
            "loop_iteration_median_ms": round(float(np.median(lp)), 3),
            "loop_iteration_p99_ms": round(float(np.percentile(lp, 99)), 3)}


def bench_liveview(config: Config, recording: str, controller: str = "mpc-dcbf", passes: int = 4,
                   block: int = 15, fps: float | None = None) -> dict:
    """See the module docstring; ``passes`` timed passes after one warm-up pass, the view toggled every ``block`` frames."""
    from go2_safety.experiment.replay import CAMERA_TOPIC, POSE_TOPIC, replay_config
    from go2_safety.liveview.client import SubscribeAll
    from go2_safety.liveview.server import LiveView
    from go2_safety.recording import RecordingReader

    if passes < 1 or block < 1:
        raise InputError(f"passes and block must be >= 1, got {passes}, {block}")
    reader = RecordingReader(recording)
    cfg = replay_config(config, reader, CAMERA_TOPIC)
    msgs = list(reader.messages([CAMERA_TOPIC, POSE_TOPIC]))
    rate = fps or cfg.camera.fps
    load_before = os.getloadavg()
    step = {"off": [], "on": []}
    loop = {"off": [], "on": []}
    cpu = {"off": [], "on": []}
    pass_diff = []
    with tempfile.TemporaryDirectory() as tmp, LiveView("127.0.0.1", free_port()) as view:
        client = SubscribeAll(view.url)
        pub_clock = time.pthread_getcpuclockid(view._thread.ident)
        try:
            pub0 = time.clock_gettime(pub_clock)
            _one_pass(cfg, msgs, controller, Path(tmp) / "warmup.mcap", None, rate, block)
            for k in range(passes):
                res = _one_pass(cfg, msgs, controller, Path(tmp) / f"pass{k}.mcap", view, rate, block,
                                first_on=k % 2 == 0)  # the same frames off in one pass, on in the next
                for mode in ("off", "on"):
                    step[mode] += res[mode][0]
                    loop[mode] += res[mode][1]
                    cpu[mode] += res[mode][2]
                pass_diff.append(round(float(np.median(res["on"][0]) - np.median(res["off"][0])), 3))
            deadline = time.monotonic() + 5.0
            while view.published < view.offered - view.dropped and time.monotonic() < deadline:
                time.sleep(0.01)
            live_stats = view.stats() | {
                "publisher_thread_cpu_ms_per_frame_on": round((time.clock_gettime(pub_clock) - pub0) * 1e3
                                                              / max(1, len(step["on"])), 4)}
        finally:
            client.close()
        client_stats = {"messages": sum(client.messages.values()), "mb": round(client.bytes / 1e6, 2),
                        "per_topic": dict(client.messages)}
    out = {"bench": "liveview", "recording": recording, "controller": controller, "fps": rate, "passes": passes,
           "block_frames": block}
    for mode in ("off", "on"):
        out[mode] = _stats(step[mode], loop[mode], cpu[mode])
    out["median_difference_ms"] = round(out["on"]["frame_to_command_median_ms"]
                                        - out["off"]["frame_to_command_median_ms"], 3)
    out["pass_median_differences_ms"] = pass_diff
    out["loop_iteration_median_difference_ms"] = round(out["on"]["loop_iteration_median_ms"]
                                                       - out["off"]["loop_iteration_median_ms"], 3)
    out["target_median_difference_ms"] = 0.5
    out["live_view"] = live_stats
    out["client"] = client_stats
    out["load_average_before_after"] = [round(load_before[0], 2), round(os.getloadavg()[0], 2)]
    out["cpu_count"] = os.cpu_count()
    return out
