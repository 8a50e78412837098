"""Checked argument types and output paths for the ``go2-safety`` commands.

Every number a command takes is bounded here, at parse time, so a bad value fails with
one line (exit 2) before any work starts: ``nan`` / ``inf`` are refused for every float
(``build_parser`` swaps a plain ``type=float`` for :func:`finite_float`), counts have a
range that bounds the run time and memory. Output paths are checked before the work
that fills them (:func:`prepare_out_file`, :func:`prepare_out_dir`).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

from go2_safety.errors import InputError


def finite_float(text: str) -> float:
    """A finite float (argparse type)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def real(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, unit: str = "") -> Callable[[str], float]:
    """An argparse type: a finite float in [lo, hi] (``lo_open``: (lo, hi]); ``unit`` goes into the message."""
    left = "(" if lo_open else "["
    span = f"{left}{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"
    suffix = f" {unit}" if unit else ""

    def parse(text: str) -> float:
        value = finite_float(text)
        below = lo is not None and (value <= lo if lo_open else value < lo)
        if below or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"must lie in {span}{suffix}, got {text}")
        return value

    parse.__name__ = "number"
    parse.bounds = (lo, hi, lo_open)  # type: ignore[attr-defined]  # read by the CLI probe test
    return parse


def count(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse type: an integer in [lo, hi]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be an integer in [{lo}, {hi}], got {text}")
        return value

    parse.__name__ = "integer"
    parse.bounds = (lo, hi, False)  # type: ignore[attr-defined]
    return parse


#: Seeds of numpy's generators: 32-bit non-negative.
seed = count(0, 2**32 - 1)


def _writable_folder(folder: Path, flag: str) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".go2-safety-write-test-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise InputError(f"{flag} {folder}: cannot write there ({err.strerror or err}); "
                         "choose a writable folder") from None


def prepare_out_file(path: str | os.PathLike[str], suffixes: Iterable[str] = (), flag: str = "--out") -> Path:
    """Check that ``path`` can be written as a file (creating its folder); InputError otherwise.

    ``suffixes``: accepted extensions (lower case, with the dot); empty: any.
    An existing file is overwritten later (re-running a command replaces its output).
    """
    p = Path(path)
    allowed = tuple(suffixes)
    if allowed and p.suffix.lower() not in allowed:
        raise InputError(f"{flag} {p}: the file name must end in {' or '.join(allowed)}")
    if p.is_dir():
        raise InputError(f"{flag} {p} is a folder; give a file name ending in {' or '.join(allowed) or 'a suffix'}")
    if p.exists() and not p.is_file():
        raise InputError(f"{flag} {p} exists and is not a regular file")
    _writable_folder(p.parent, flag)
    if p.exists():
        try:
            with open(p, "ab"):
                pass
        except OSError as err:
            raise InputError(f"{flag} {p}: cannot overwrite it ({err.strerror or err})") from None
    return p


def prepare_out_dir(path: str | os.PathLike[str], flag: str = "--out") -> Path:
    """Create the output folder ``path`` (or check an existing one) and that it is writable; InputError otherwise."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"{flag} {p} exists and is not a folder; pass a folder path")
    _writable_folder(p, flag)
    return p


def plot_suffixes() -> tuple[str, ...]:
    """File extensions matplotlib can write (``.png``, ``.pdf``, ``.svg``, ...)."""
    from matplotlib.backend_bases import FigureCanvasBase

    return tuple(sorted(f".{k}" for k in FigureCanvasBase.get_supported_filetypes()))


def save_figure(out: Path, name: str, data: dict, plot: Callable[[Path], object]) -> Path:
    """Write a figure's numbers to ``out/name.json`` and ``plot(out/name.png)``; returns the PNG's path."""
    png, numbers = out / f"{name}.png", out / f"{name}.json"
    numbers.write_text(json.dumps(data) + "\n", encoding="utf-8")
    plot(png)
    logging.getLogger(__name__).info("wrote %s and %s", png, numbers)
    return png


def print_result(result: Mapping, as_json: bool, line: str = "{k}: {v}") -> None:
    """Print a command's result: one JSON object (``--json``), else ``line`` formatted with each
    key ``k`` and value ``v`` (e.g. ``"{k:>14}: {v}"``)."""
    if as_json:
        print(json.dumps(result))
        return
    for k, v in result.items():
        print(line.format(k=k, v=v))
