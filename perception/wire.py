"""The perception message: :class:`PerceptionResult`, what the planning side reads of it, and its wire form.

One type travels both ways a frame can reach the planner: in-process (``Pipeline.step``
hands the result on as is) and between Zenoh nodes (:func:`encode_perception` on the
camera host, :func:`decode_perception` on the robot's computer, which gives back a
:class:`PerceptionResult`). Every field of the dataclass has a wire codec below or is named
in ``LOCAL_ONLY``; a field added without either makes encoding and decoding raise
``TypeError`` (so every node-path test fails at once, instead of the planner node raising
``AttributeError`` on the new field and commanding zero while the in-process tests pass).

Wire form (little-endian): ``uint32 n``, then ``n`` bytes of UTF-8 JSON (the scalar and
per-obstacle fields, the grid shape and layer count, and the optional publish time
``sent`` [s, the sender's monotonic clock]), then the static layer and each dynamic layer
as ``numpy.packbits`` of the (rows, cols) boolean grid, row-major. Floats travel as JSON
numbers (Python's shortest round-trip repr): decoding gives back the same float64 values.
``image_coverage`` (working-resolution pixels, for drawing) stays on the camera host: it is
None after decoding.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from functools import cache
from typing import Any, NamedTuple, Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from go2_safety.errors import InputError


@dataclass(frozen=True)
class PerceptionResult:
    """Output of one :meth:`perception.pipeline.PerceptionPipeline.step`.

    Attributes:
        stamp: frame time [s].
        ok: the frame was processed and is on time (fresh estimates).
        gap: frames are missing before this one, or this one is unusable or stale.
        status: frame status (``ok``, ``dropped``, ``stale``, ``undecodable``,
            ``wrong_size``, ``out_of_order``).
        detail: what was wrong, one line ("" when ok).
        dropped_frames: frames estimated missing before this one [-].
        age_s: time since the last processed frame's stamp [s] (0 when ok).
        static_occupancy: bool (rows, cols) walls, arena border, ramp.
        dynamic_layers: bool (rows, cols) per obstacle, not buffered.
        track_ids: (n,) int stable obstacle ids.
        centroids: (n, 2) obstacle floor positions [m] (at ``perception.obstacle_height``).
        velocities_flow: (n, 2) low-passed flow velocities [m/s] (0 where not yet valid).
        flow_valid: (n,) bool, a flow velocity has been measured.
        velocities_kf: (n, 2) Kalman-filter velocities [m/s].
        image_coverage: uint8 (h, w) obstacle coverage (255 = covered) at the working
            resolution, or None for an unusable frame (and after :func:`decode_perception`).
        timings_ms: per-stage wall time [ms]: decode, segment, grid, flow, total.
    """

    stamp: float
    ok: bool
    gap: bool
    status: str
    detail: str
    dropped_frames: int
    age_s: float
    static_occupancy: NDArray[np.bool_]
    dynamic_layers: list[NDArray[np.bool_]]
    track_ids: NDArray[np.int64]
    centroids: NDArray[np.float64]
    velocities_flow: NDArray[np.float64]
    flow_valid: NDArray[np.bool_]
    velocities_kf: NDArray[np.float64]
    image_coverage: NDArray[np.uint8] | None
    timings_ms: dict[str, float] = field(default_factory=dict)

    @property
    def image_mask(self) -> NDArray[np.bool_] | None:
        """bool (h, w) obstacle pixels (coverage >= 1/2) at the working resolution."""
        return None if self.image_coverage is None else self.image_coverage >= 128

    def full_resolution_mask(self, width: int, height: int) -> NDArray[np.bool_] | None:
        """bool (height, width) obstacle pixels: the coverage upsampled bilinearly, >= 1/2."""
        if self.image_coverage is None:
            return None
        return cv2.resize(self.image_coverage, (width, height), interpolation=cv2.INTER_LINEAR) >= 128

    @property
    def occupancy(self) -> NDArray[np.bool_]:
        """bool (rows, cols): static layer or any dynamic layer."""
        occ = self.static_occupancy.copy()
        for layer in self.dynamic_layers:
            occ |= layer
        return occ


class ObstacleLayers(Protocol):
    """What the planning side (``SafetyStage``, ``PlanningStage``) reads of a perception message.

    :class:`PerceptionResult` has all of it, in-process and after :func:`decode_perception`.
    """

    @property
    def stamp(self) -> float: ...  # capture time [s]

    @property
    def ok(self) -> bool: ...  # fresh estimates: rebuild the safety field

    @property
    def detail(self) -> str: ...  # what was wrong ("" when ok)

    @property
    def static_occupancy(self) -> NDArray[np.bool_]: ...  # (rows, cols)

    @property
    def dynamic_layers(self) -> Sequence[NDArray[np.bool_]]: ...  # (rows, cols) each

    @property
    def velocities_kf(self) -> NDArray[np.float64]: ...  # (n, 2) [m/s]

    @property
    def velocities_flow(self) -> NDArray[np.float64]: ...  # (n, 2) [m/s]

    @property
    def flow_valid(self) -> NDArray[np.bool_]: ...  # (n,)

    @property
    def timings_ms(self) -> dict[str, float]: ...  # per-stage wall time [ms]


class WireMessage(NamedTuple):
    """A decoded perception message: the result, and its publish time on the sender's clock (None: not sent)."""

    result: PerceptionResult
    sent: float | None


def _floats(cols: int) -> tuple[Callable[[Any], Any], Callable[[Any], Any]]:
    if cols:
        return (lambda v: np.asarray(v, float).reshape(-1, cols).tolist(),
                lambda v: np.asarray(v, float).reshape(-1, cols))
    return lambda v: np.asarray(v, float).reshape(-1).tolist(), lambda v: np.asarray(v, float).reshape(-1)


_SCALARS: dict[str, type] = {"stamp": float, "ok": bool, "gap": bool, "status": str, "detail": str,
                             "dropped_frames": int, "age_s": float}
_ARRAYS: dict[str, tuple[Callable[[Any], Any], Callable[[Any], Any]]] = {
    "track_ids": (lambda v: np.asarray(v, np.int64).reshape(-1).tolist(), lambda v: np.asarray(v, np.int64).reshape(-1)),
    "centroids": _floats(2),
    "velocities_flow": _floats(2),
    "flow_valid": (lambda v: np.asarray(v, bool).reshape(-1).tolist(), lambda v: np.asarray(v, bool).reshape(-1)),
    "velocities_kf": _floats(2),
    "timings_ms": (lambda v: {str(k): float(x) for k, x in v.items()}, lambda v: {str(k): float(x) for k, x in v.items()}),
}
_GRIDS = ("static_occupancy", "dynamic_layers")  # packed bits after the JSON head
#: fields that stay on the camera host (None after decoding)
LOCAL_ONLY = ("image_coverage",)


@cache
def _check_codecs() -> None:
    """Every PerceptionResult field has a codec or is local only (else TypeError naming it)."""
    known = set(_SCALARS) | set(_ARRAYS) | set(_GRIDS) | set(LOCAL_ONLY)
    missing = [f.name for f in fields(PerceptionResult) if f.name not in known]
    if missing:
        raise TypeError(f"PerceptionResult field(s) {', '.join(missing)} have no wire codec: add each to "
                        "perception.wire (_SCALARS, _ARRAYS) or to LOCAL_ONLY")


def encode_perception(p: PerceptionResult, sent: float | None = None) -> bytes:
    """PerceptionResult -> bytes (see the module docstring); ``sent``: publish time [s, sender's monotonic clock]."""
    _check_codecs()
    static = np.asarray(p.static_occupancy, dtype=bool)
    head: dict[str, Any] = {name: kind(getattr(p, name)) for name, kind in _SCALARS.items()}
    head.update({name: enc(getattr(p, name)) for name, (enc, _) in _ARRAYS.items()})
    head["shape"] = list(static.shape)
    head["layers"] = len(p.dynamic_layers)
    if sent is not None:
        head["sent"] = float(sent)
    body = json.dumps(head).encode()
    grids = [np.packbits(static, axis=None)]
    for g in p.dynamic_layers:
        g = np.asarray(g, bool)
        if g.shape != static.shape:
            raise InputError(f"dynamic layer of shape {g.shape}: every layer must have the static layer's {static.shape}")
        grids.append(np.packbits(g, axis=None))
    return struct.pack("<I", len(body)) + body + b"".join(g.tobytes() for g in grids)


def decode_perception(data: bytes) -> WireMessage:
    """bytes -> (PerceptionResult, sent); a malformed message raises InputError."""
    _check_codecs()
    try:
        (n,) = struct.unpack_from("<I", data, 0)
        head = json.loads(bytes(data[4:4 + n]))
        rows, cols = (int(v) for v in head["shape"])
        size = (rows * cols + 7) // 8
        off = 4 + n
        count = 1 + int(head["layers"])
        if len(data) != off + count * size:
            raise ValueError(f"expected {off + count * size} bytes, got {len(data)}")
        buf = np.frombuffer(data, dtype=np.uint8, offset=off)
        grids = [np.unpackbits(buf[i * size:(i + 1) * size])[: rows * cols].reshape(rows, cols).astype(bool)
                 for i in range(count)]
        values: dict[str, Any] = {name: kind(head[name]) for name, kind in _SCALARS.items()}
        values.update({name: dec(head[name]) for name, (_, dec) in _ARRAYS.items()})
        result = PerceptionResult(static_occupancy=grids[0], dynamic_layers=grids[1:],
                                  **values, **{name: None for name in LOCAL_ONLY})
        sent = head.get("sent")
        return WireMessage(result, None if sent is None else float(sent))
    except (struct.error, ValueError, KeyError, TypeError, AttributeError) as err:
        raise InputError(f"malformed perception message ({len(data)} bytes): {err}") from None
