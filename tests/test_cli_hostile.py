"""Every command of the CLI against a battery of hostile inputs (issue 13, finding 6).

The parser is enumerated: every argument of every command must be classified below (a new
argument without a class fails :func:`test_every_argument_is_classified`). Each hostile case
runs in process through ``go2_safety.cli.main`` and must end with exit code 2, one line on
stderr that names the bad argument or file, and no traceback. Nothing here needs a robot,
a camera or a network: every case fails before the command would start its work (a case
that does not is stopped by an alarm and fails).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import struct

import cv2
import numpy as np
import pytest

from go2_safety.cli import build_parser, iter_parsers, main

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
RECORDING = ROOT / "data" / "recordings" / "dodgeball_seed0.mcap"
CASE_TIMEOUT_S = int(os.environ.get("GO2_HOSTILE_CASE_TIMEOUT_S", "20"))  # per case; a hang fails the case


COMMANDS = dict(iter_parsers(build_parser()))
FLAGS = (argparse._StoreTrueAction, argparse._HelpAction, argparse._VersionAction, argparse._CountAction)
#: Free-text arguments: hostile values of their own, or None (any text is valid: a filter, a key prefix, a URI
#: whose consumer reports a bad one itself, an endpoint checked by the bridge's own tests).
TEXT = {
    (("grid-to-h",), "footprint"): ["100,100,2,2", "nan,0.4,1.2,4", "0.8,0.4", "big", "-1,0.4,1.2,4", "inf,1,1,2"],
    (("calibrate",), "points"): "points",
    (("calibrate",), "aruco"): None,
    (("calibrate",), "dictionary"): None,
    (("calibrate",), "intrinsics"): ["/no/such/clip.mp4", "{dir}/a_dir.npy"],
    (("calibrate",), "board"): ["chessboard:0x0:0.1", "nonsense", "chessboard:9x6:nan", "charuco:5x5:0.1:0.2",
                                "chessboard:100000x100000:0.1"],
    (("recording", "replay"), "topics"): None,
    (("replay",), "camera_topic"): ["/no/such/topic"],
    (("replay",), "pose_topic"): None,  # a missing topic falls back to the recording's only pose topic
    (("replay",), "tf_child_frame"): None,
    (("perceive",), "uri"): None,
    (("bench", "liveview"), "controller"): ["no-such-controller"],
    (("bench", "segmentation"), "variations"): ["no-such-scene"],
    (("bench", "segmentation"), "segmenters"): ["no-such-segmenter"],
    (("sim-go2",), "listen"): None,
    (("sim-go2",), "connect"): None,
    (("node", "perception"), "prefix"): None,
    (("node", "planner"), "prefix"): None,
    (("calibrate-robot",), "points"): ["nan,1", "1", "a,b", "inf,2"],
    **{(c, "foxglove"): ["nohost", "127.0.0.1:99999", ":"]
       for c in (("experiment", "dodgeball"), ("replay",), ("run",), ("sim-go2",))},
}


def kind(cmd: tuple[str, ...], action: argparse.Action) -> str:
    """yaml | mcap | grid | image | out_file | out_dir | number | flag | text."""
    dest = action.dest
    if isinstance(action, FLAGS) or action.choices is not None:
        return "flag"  # argparse itself refuses a value outside the choices
    if dest in ("config", "scenario", "base_config") or (cmd == ("config", "check") and dest == "file"):
        return "yaml"
    if dest in ("file", "recording", "input"):
        return "mcap"
    if dest == "grid":
        return "grid"
    if dest == "image":
        return "image"
    if dest == "ros2":
        return "out_dir"
    if dest == "out":
        return "out_dir" if cmd[0] in ("paper", "experiment", "rehearse") else "out_file"
    if dest in ("plot", "output", "truth_out", "write_config"):
        return "out_file"
    if action.type is not None:
        return "number"
    return "text"


def test_every_argument_is_classified():
    unclassified = [(c, a.dest) for c, p in COMMANDS.items() for a in p._actions
                    if kind(c, a) == "text" and (c, a.dest) not in TEXT]
    assert not unclassified, f"add these arguments to the hostile battery: {unclassified}"
    # every number is bounded by a checked type, not a plain int / float
    plain = [(c, a.dest) for c, p in COMMANDS.items() for a in p._actions if a.type in (int, float)]
    assert not plain, plain


# --- fixtures: hostile files --------------------------------------------------------------------


def _bomb(levels: int = 9, fan: int = 10) -> str:
    lines = ["a0: &a0 [" + ",".join(["x"] * fan) + "]"]
    lines += [f"a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * fan) + "]" for i in range(1, levels)]
    return "\n".join(lines) + "\n"


YAML_TEXT = {
    "non_utf8.yaml": b'name: "caf\xe9 \xff"\n',
    "utf16.yaml": "name: x\n".encode("utf-16"),
    "deep_flow.yaml": ("a: " + "[" * 5000 + "]" * 5000 + "\n").encode(),
    "deep_block.yaml": ("\n".join(" " * i + f"k{i}:" for i in range(200)) + " 1\n").encode(),
    "bomb.yaml": _bomb().encode(),  # 10^9 nodes once expanded (2.1 GB in the report)
    "dup_key.yaml": b"bridge:\n  stale_s: 0.2\n  stale_s: 9\n",
    "huge.yaml": b"# padding\n" * 120_000,  # 1.2 MB
    "two_docs.yaml": b"name: a\n---\nname: b\n",
    "a_list.yaml": b"- 1\n- 2\n",
    "garbage.yaml": np.random.default_rng(0).bytes(512),
    "bad_syntax.yaml": b"a: [1, 2\nb: {\n",
    "python_tag.yaml": b"name: !!python/object/apply:os.system ['true']\n",
    "stale_inf.yaml": b"bridge:\n  stale_s: .inf\n",
    "state_stale_huge.yaml": b"bridge:\n  state_stale_s: 1e308\n",
    "rate_tiny.yaml": b"bridge:\n  rate_hz: 1e-9\n",
    "camera_stale.yaml": b"camera:\n  stale_s: 5\n",
    "alpha_nan.yaml": b"controller:\n  alpha: .nan\n",
    "resolution_tiny.yaml": b"arena:\n  resolution: 1e-300\n",
    "foot_speed_nan.yaml": b"foot_speed: .nan\n",
}


def _npy_header_only(path, shape):
    """A .npy whose header claims ``shape`` float64 but holds no data."""
    header = repr({"descr": "<f8", "fortran_order": False, "shape": shape}).encode()
    header += b" " * (64 - (10 + len(header) + 1) % 64) + b"\n"
    path.write_bytes(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile")
    f = {"dir": d}
    for name, data in YAML_TEXT.items():
        (d / name).write_bytes(data)
    (d / "a_dir.yaml").mkdir()
    (d / "a_dir.mcap").mkdir()
    (d / "a_dir.npy").mkdir()
    (d / "empty.mcap").write_bytes(b"")
    (d / "garbage.mcap").write_bytes(np.random.default_rng(1).bytes(4096))
    (d / "text.mcap").write_text("not a recording\n")
    (d / "zero_bytes.npy").write_bytes(b"")
    np.save(d / "empty_2d.npy", np.zeros((0, 5)))
    np.save(d / "one_d.npy", np.zeros(40))
    np.save(d / "nan.npy", np.full((20, 20), np.nan))
    np.save(d / "objects.npy", np.array([{"a": 1}] * 4, dtype=object), allow_pickle=True)
    (d / "text.npy").write_text("hello\n")
    _npy_header_only(d / "claims_huge.npy", (200_000, 200_000))
    (d / "garbage.png").write_bytes(np.random.default_rng(2).bytes(300))
    (d / "empty.png").write_bytes(b"")
    # valid inputs for the arguments that are not under test
    grid = np.zeros((40, 40))
    grid[15:25, 15:25] = 1
    np.save(d / "grid.npy", grid)
    cv2.imwrite(str(d / "frame.png"), np.zeros((480, 640, 3), np.uint8))
    cv2.imwrite(str(d / "small.png"), np.zeros((10, 10, 3), np.uint8))
    (d / "base.yaml").write_text("name: t\ncamera: {source: opencv, uri: '0', width: 640, height: 480}\n")
    (d / "a_file.txt").write_text("x\n")
    return f


def _points() -> list[str]:
    # an overhead camera at (1.8, 1.8, 3.2) m, f = 330 px: u = 320 + 330/3.2 (x - 1.8), v = 240 - 330/3.2 (y - 1.8)
    fl = [(0.5, 0.5), (3.1, 0.5), (3.1, 3.1), (0.5, 3.1), (1.7, 2.2)]
    k = 330.0 / 3.2
    return [f"{320 + k * (x - 1.8)},{240 - k * (y - 1.8)},{x},{y}" for x, y in fl]


def base_args(cmd: tuple[str, ...], files) -> dict[str, list[str]]:
    """Valid values (by dest) of the arguments a command requires."""
    d = files["dir"]
    sim = [str(ROOT / "configs" / "sim.yaml")]
    return {
        ("config", "check"): {"file": sim},
        ("grid-to-h",): {"grid": [str(d / "grid.npy")], "resolution": ["0.03"], "out": [str(d / "o" / "h.npz")]},
        ("record-scenario",): {"out": [str(d / "o" / "r.mcap")]},
        ("recording", "info"): {"file": [str(RECORDING)]},
        ("recording", "replay"): {"file": [str(RECORDING)]},
        ("recording", "recover"): {"input": [str(RECORDING)], "output": [str(d / "o" / "rec.mcap")]},
        ("recording", "export"): {"input": [str(RECORDING)], "ros2": [str(d / "o" / "bag")]},
        ("calibrate",): {"image": [str(d / "frame.png")], "points": _points(), "config": [str(d / "base.yaml")],
                         "out": [str(d / "o" / "cal.yaml")]},
        ("replay",): {"recording": [str(RECORDING)], "out": [str(d / "o" / "ann.mcap")]},
        ("run",): {"config": sim},
        ("node", "perception"): {"config": sim},
        ("node", "planner"): {"config": sim},
        ("robot-cmd",): {"name": ["stop-move"]},
        ("calibrate-robot",): {"config": sim, "points": ["1,1", "2.5,2"], "out": [str(d / "o" / "reg.yaml")]},
    }.get(cmd, {})


#: Arguments whose hostile values need another base than the command's usual one: (drop, add).
LENS = ({"points", "image"}, {"intrinsics": ["/no/such/clip.mp4"]})
BASE_CHANGES = {(("calibrate",), "intrinsics"): LENS, (("calibrate",), "board"): LENS,
                (("sim-lab",), "base_config"): (set(), {"write_config": ["{dir}/o/live.yaml"]})}


def case_args(cmd, action, values, files) -> dict[str, list[str]]:
    base = base_args(cmd, files)
    drop, add = BASE_CHANGES.get((cmd, action.dest), (set(), {}))
    add = {k: [v.format(dir=files["dir"]) for v in vs] for k, vs in add.items()}
    return {**{k: v for k, v in base.items() if k not in drop}, **add, action.dest: values}


def argv_for(cmd: tuple[str, ...], values: dict[str, list[str]]) -> list[str]:
    """The command line of ``cmd`` with these values by dest (positionals in the parser's order)."""
    parser = COMMANDS[cmd]
    pos, opt = [], []
    for action in parser._actions:
        if action.dest not in values:
            continue
        if action.option_strings:
            opt += [action.option_strings[-1], *values[action.dest]]
        else:
            pos += values[action.dest]
    return [*cmd, *pos, *opt]


def _number_values(action: argparse.Action) -> list[str]:
    """Values no number argument may take: non-finite, not a number, and outside its bounds.

    Without declared bounds (``type.bounds``, see go2_safety.cli_args), -5 and 10^12 stand for
    "out of range": every unbounded number of the CLI is a count, a duration or a rate.
    """
    vals = ["nan", "inf", "-inf", "1e999", "abc"]
    bounds = getattr(action.type, "bounds", None)
    if bounds is None:
        return [*vals, "-5", "1000000000000"]
    lo, hi, lo_open = bounds
    if lo is not None:
        vals.append(repr(lo) if lo_open else repr(lo - 1))
    if hi is not None:
        vals.append(repr(hi * 2 + 1))
    vals += [v for v in ("-5", "1000000000000")
             if (lo is not None and float(v) < lo) or (hi is not None and float(v) > hi)]
    return list(dict.fromkeys(vals))


def hostile_cases(files):
    d = files["dir"]
    yaml_bad = [str(d / n) for n in YAML_TEXT] + [str(d / "a_dir.yaml"), str(d / "missing.yaml")]
    mcap_bad = [str(d / n) for n in ("empty.mcap", "garbage.mcap", "text.mcap", "a_dir.mcap", "missing.mcap")]
    grid_bad = [str(d / n) for n in ("zero_bytes.npy", "empty_2d.npy", "one_d.npy", "nan.npy", "objects.npy",
                                     "text.npy", "claims_huge.npy", "a_dir.npy", "missing.npy", "garbage.png")]
    image_bad = [str(d / n) for n in ("garbage.png", "empty.png", "small.png", "a_dir.npy", "missing.png")]
    under_file = d / "a_file.txt" / "sub"
    for cmd, parser in COMMANDS.items():
        for action in parser._actions:
            k = kind(cmd, action)
            n = 2 if action.nargs == 2 else 1
            if k == "number":
                for v in _number_values(action):
                    yield cmd, action, [v] * n, action.option_strings[-1]
            elif k in ("yaml", "mcap", "grid", "image"):
                bad = {"yaml": yaml_bad, "mcap": mcap_bad, "grid": grid_bad, "image": image_bad}[k]
                for path in bad:
                    yield cmd, action, [path], path.rsplit("/", 1)[-1]
            elif k == "out_file":
                suffix = {"plot": ".png", "write_config": ".yaml"}.get(action.dest, {"grid-to-h": ".npz", "calibrate": ".yaml",
                                                            "calibrate-robot": ".yaml"}.get(cmd[0], ".mcap"))
                yield cmd, action, [str(d)], str(d).rsplit("/", 1)[-1]  # an existing folder
                yield cmd, action, [str(under_file / f"x{suffix}")], "a_file.txt"  # a folder that cannot exist
                yield cmd, action, [f"/proc/go2-safety/x{suffix}"], "/proc/go2-safety"  # not writable, even as root
                yield cmd, action, [str(d / "o" / "x.unknownext")], "x.unknownext"  # a suffix nothing writes
            elif k == "out_dir":
                yield cmd, action, [str(d / "a_file.txt")], "a_file.txt"  # an existing file
                yield cmd, action, [str(under_file)], "a_file.txt"
                yield cmd, action, ["/proc/go2-safety/out"], "/proc/go2-safety"
            elif k == "text":
                values = TEXT.get((cmd, action.dest))  # unclassified: test_every_argument_is_classified fails
                if values == "points":
                    pts = _points()
                    for bad in (["nan,1,2,3", *pts[1:]], ["1,2,3", *pts[1:]], pts[:3], pts[:4],
                                [p.split(",")[1] + "," + p.split(",")[0] + "," + ",".join(p.split(",")[2:]) for p in pts]):
                        yield cmd, action, bad, "point"
                elif values:
                    for v in values:
                        v = v.format(dir=d)
                        yield cmd, action, [v], v if "/" in v else action.option_strings[-1]


class _Hung(Exception):
    pass


@contextlib.contextmanager
def _deadline(seconds: int):
    def on_alarm(signum, frame):
        raise _Hung(f"still running after {seconds} s: the bad input was not refused before the work")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def run_case(argv, capsys) -> tuple[int, str]:
    capsys.readouterr()
    with _deadline(CASE_TIMEOUT_S):
        try:
            code = main(["-q", *argv])
        except SystemExit as done:  # the old main let argparse exit
            code = done.code
    return code, capsys.readouterr().err


def test_hostile_inputs_fail_with_one_line_and_exit_2(files, capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # default outputs (out/..., configs/calibrated.yaml) land in a scratch folder
    failures = []
    n = 0
    for cmd, action, values, needle in hostile_cases(files):
        argv = argv_for(cmd, case_args(cmd, action, values, files))
        n += 1
        try:
            code, err = run_case(argv, capsys)
        except _Hung as hung:
            failures.append(f"{' '.join(argv)}: {hung}")
            continue
        except BaseException as exc:  # noqa: BLE001 -- a traceback is exactly what this test looks for
            failures.append(f"{' '.join(argv)}: raised {type(exc).__name__}: {exc}"[:400])
            continue
        lines = [ln for ln in err.strip().splitlines() if ln.strip()]
        problem = None
        if code != 2:
            problem = f"exit {code}"
        elif "Traceback" in err:
            problem = "traceback"
        elif len(lines) != 1:
            problem = f"{len(lines)} lines on stderr"
        elif "error" not in lines[0] or needle not in lines[0]:
            problem = f"message does not name {needle!r}"
        if problem:
            failures.append(f"{' '.join(argv)}: {problem}: {err.strip()[:300]!r}")
    assert n > 300
    assert not failures, f"{len(failures)} of {n} hostile inputs not refused cleanly:\n" + "\n".join(failures)


def test_config_bomb_and_deep_nesting_fail_fast_and_clearly(files, capsys):
    """The 10^9-node alias bomb and 5000-deep nesting: a one-line error naming the cause (no RecursionError)."""
    d = files["dir"]
    code, err = run_case(["config", "check", str(d / "bomb.yaml")], capsys)
    assert code == 2 and "alias bomb" in err and "100000 nodes" in err
    code, err = run_case(["config", "check", str(d / "deep_block.yaml")], capsys)
    assert code == 2 and "nested deeper than 32 levels" in err
    code, err = run_case(["config", "check", str(d / "deep_flow.yaml")], capsys)
    assert code == 2 and ("nest" in err) and "Recursion" not in err
    code, err = run_case(["config", "check", str(d / "non_utf8.yaml")], capsys)
    assert code == 2 and "not UTF-8" in err and "line 1" in err
    code, err = run_case(["config", "check", str(d / "dup_key.yaml")], capsys)
    assert code == 2 and "duplicate key 'stale_s'" in err and "line 3" in err
