"""CLI: ``go2-safety grid-to-h`` and ``go2-safety bench poisson``."""

from __future__ import annotations

import argparse
import logging

from pydantic import ValidationError

from go2_safety.cli_args import count, plot_suffixes, prepare_out_file, print_result, real
from go2_safety.config._base import format_validation_error
from go2_safety.config.arena import FootprintConfig
from go2_safety.config.poisson import PoissonConfig
from go2_safety.errors import InputError
from poisson_h.bench import run_bench
from poisson_h.footprint import PAPER_FOOTPRINT
from poisson_h.geometry import GridGeometry, load_occupancy
from poisson_h.gridio import grid_to_h, plot_h, save_h

log = logging.getLogger(__name__)


def parse_footprint(text: str, yaw: float | None = None) -> FootprintConfig | None:
    """'none' -> None, 'go2' -> defaults, 'paper' -> the authors' (L 0.80, W 0.40, m 1.2, p 4),
    'L,W,m,p' -> a superellipse. Buffered at ``yaw`` [rad] when given, else yaw-conservative."""
    if text == "none":
        return None
    if text in ("go2", "paper"):
        fp = FootprintConfig() if text == "go2" else PAPER_FOOTPRINT
    else:
        parts = text.split(",")
        try:
            length, width, margin, exponent = (float(p) for p in parts)
        except ValueError:
            raise InputError(f"--footprint must be none, go2, paper or L,W,m,p (metres, metres, -, -), got {text!r}") from None
        try:
            fp = FootprintConfig(length=length, width=width, margin=margin, exponent=exponent)
        except ValidationError as err:
            raise InputError(f"--footprint {text!r} (L,W,m,p): {format_validation_error(err, 'footprint')}") from None
    return fp.replace(yaw_conservative=yaw is None)


def _grid_to_h(args: argparse.Namespace) -> int:
    if args.yaw is not None and args.footprint == "none":
        raise InputError("--yaw needs a --footprint (go2, paper or L,W,m,p) to buffer with")
    footprint = parse_footprint(args.footprint, args.yaw)
    prepare_out_file(args.out, (".npz",))
    if args.plot:
        prepare_out_file(args.plot, plot_suffixes(), "--plot")
    occ = load_occupancy(args.grid, threshold=args.threshold)
    geometry = GridGeometry(origin=tuple(args.origin), resolution=args.resolution, shape=occ.shape)
    cfg = PoissonConfig(forcing=args.forcing, solver=args.solver)
    h, buffered, info = grid_to_h(occ, geometry, footprint, cfg, args.yaw)
    out = save_h(args.out, h, geometry, info, cfg, args.footprint)
    print(f"wrote {out}: h {h.shape}, max h {h.max():.3f} m, min h {h.min():.3f} m, "
          f"solver {cfg.solver}, relative residual {info.residual:.1e}, {info.seconds * 1e3:.1f} ms")
    if args.plot:
        print(f"wrote {plot_h(args.plot, h, geometry, buffered)}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    result = run_bench(repeats=args.repeats)
    print_result(result, args.json)
    return 0


def register(reg) -> None:
    p = reg.command("grid-to-h", "occupancy grid (PNG/NPY) -> Poisson safety function h (.npz)", _grid_to_h)
    p.add_argument("grid", help="occupancy grid: .npy (nonzero = occupied) or image (dark = occupied)")
    p.add_argument("--resolution", type=real(1e-4, 10.0, unit="m"), required=True, help="cell size (1e-4 .. 10) [m]")
    p.add_argument("--origin", type=real(-1e4, 1e4, unit="m"), nargs=2, default=(0.0, 0.0), metavar=("X", "Y"),
                   help="world position of the grid's lower-left corner [m]")
    p.add_argument("--footprint", default="none",
                   help="none (grid already buffered, default), go2, paper (the authors' L 0.80 W 0.40 m 1.2 p 4), "
                        "or L,W,m,p (metres, metres, -, -); yaw-conservative unless --yaw is given")
    p.add_argument("--yaw", type=real(-100.0, 100.0, unit="rad"), default=None,
                   help="buffer with the footprint at this robot yaw [rad] instead of the yaw-swept disk")
    p.add_argument("--threshold", type=real(0.0, 1.0, lo_open=True), default=0.5, help="image pixels darker than this fraction are occupied")
    p.add_argument("--forcing", choices=("guidance", "average_flux"), default="guidance",
                   help="guidance field (the authors' method, default) or average flux")
    p.add_argument("--solver", choices=("fast", "direct"), default="fast")
    p.add_argument("--out", required=True, help="output .npz (h, grad_x, grad_y, metadata)")
    p.add_argument("--plot", default=None, help="also write a plot of h (.png, .pdf, .svg, ...)")
    b = reg.bench("poisson", "11 Poisson slices on 120x120 and 240x240 grids: fast vs direct", _bench)
    b.add_argument("--repeats", type=count(1, 1000), default=15, help="timed repetitions per solver [-]")
