"""The perception stage: camera frame -> obstacle layers on the floor grid, velocities.

``PerceptionPipeline.step(stamp, image, robot_pose)`` decodes and checks the frame,
segments it, masks the robot out, extracts blobs, tracks them, warps each onto the grid
(one dynamic layer per obstacle, *not* buffered by the robot footprint: poisson_h's
builder does that) and estimates each obstacle's velocity twice: Farnebäck flow on its
consecutive mask grids (low-pass filtered) and a constant-velocity Kalman filter on its
centroid. A frame that cannot be used gives a result with ``ok = False, gap = True``
that repeats the last known obstacles; the next good frame carries on.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from go2_safety.config import Config
from go2_safety.errors import ConfigError, InputError
from perception.frames import Frame, FrameMonitor, FrameStatus, Payload
from perception.geometry import CameraModel
from perception.grid import static_layer
from perception.occupancy import GridWarp, robot_image_mask, to_full, to_working
from perception.segmentation import Segmenter
from perception.segmentation.blobs import Blob, RefinedBlob, extract_blobs, refine_blobs
from perception.tracking import Track, associate
from perception.velocity import ConstantVelocityKF, FlowVelocity
from poisson_h import GridGeometry

log = logging.getLogger(__name__)

STAGES = ("decode", "segment", "grid", "flow")


@dataclass(frozen=True)
class PerceptionResult:
    """Output of one :meth:`PerceptionPipeline.step`.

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
            resolution, or None for an unusable frame.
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


def _read_image(path: str, monitor: FrameMonitor, what: str) -> NDArray[np.uint8]:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"perception.{what}: no such image file {p}")
    frame = FrameMonitor(monitor.width, monitor.height, monitor.fps, monitor.stale_s, monitor.scale).check(0.0, p.read_bytes())
    if frame.image is None:
        raise ConfigError(f"perception.{what}: {p}: {frame.detail}")
    return frame.image


def _unrefined(blobs: list[Blob]) -> list[RefinedBlob]:
    """Binary coverage of each blob (edge refinement off)."""
    return [RefinedBlob(b, b.bbox[0], b.bbox[1], b.mask.astype(np.float32), b.centroid) for b in blobs]


class PerceptionPipeline:
    """Camera frames -> obstacle layers and velocities (see the module docstring).

    Args:
        config: the full configuration (camera, arena, footprint, perception sections).
        segmenter: a ready segmenter; None builds the one ``perception.segmenter`` names
            (prompt and background from their images, or from the first usable frame).
        camera: camera model; None builds it from ``config.camera``.
    """

    def __init__(self, config: Config, segmenter: Segmenter | None = None, camera: CameraModel | None = None) -> None:
        self.config = config
        cam, p = config.camera, config.perception
        self.scale = int(p.decode_scale)
        self.monitor = FrameMonitor(cam.width, cam.height, cam.fps, cam.stale_s, self.scale)
        self.camera = camera or CameraModel.from_config(cam)
        self.grid = GridGeometry.from_arena(config.arena)
        self.static_occupancy = static_layer(self.grid, config.arena.safe_region, p.static_polygons)
        self.warp = GridWarp(self.camera, self.grid, self.scale, p.obstacle_height)
        self.segmenter = segmenter
        self.min_area = max(1, int(round(p.min_area_px / self.scale**2)))
        self.tracks: list[Track] = []
        self._next_id = 0
        self._last: PerceptionResult | None = None

    # -- segmenter ------------------------------------------------------------------
    def _make_segmenter(self, first: NDArray[np.uint8]) -> Segmenter:
        p = self.config.perception
        if p.segmenter == "prompt":
            from perception.segmentation.prompt import PromptSegmenter

            img = _read_image(p.prompt_image, self.monitor, "prompt_image") if p.prompt_image else first
            pos = to_working(np.asarray(p.positive_prompts, float).reshape(-1, 2), self.scale)
            neg = to_working(np.asarray(p.negative_prompts, float).reshape(-1, 2), self.scale)
            return PromptSegmenter(img, pos, neg, radius=p.prompt_radius_px / self.scale)
        if p.segmenter == "background":
            from perception.segmentation.background import BackgroundSegmenter

            bg = _read_image(p.background_image, self.monitor, "background_image") if p.background_image else None
            return BackgroundSegmenter(bg, p.background_threshold)
        from perception.segmentation.cnn import CnnSegmenter

        return CnnSegmenter.load(p.cnn_weights)

    # -- step -----------------------------------------------------------------------
    def step(self, stamp: float, image: Payload, robot_pose: tuple[float, float, float] | None = None,
             received: float | None = None) -> PerceptionResult:
        """Process one frame.

        Args:
            stamp: capture time [s].
            image: BGR uint8 (H, W, 3) full-resolution array, or JPEG/PNG bytes.
            robot_pose: (x [m], y [m], yaw [rad]) of the robot, masked out; None if unknown.
            received: receipt time [s] on the stamp's clock (live sources), for staleness.
        """
        t0 = time.perf_counter()
        frame = self.monitor.check(stamp, image, received)
        t1 = time.perf_counter()
        if frame.image is None:
            log.warning("perception: frame at %.3f s unusable (%s): %s", frame.stamp, frame.status.value, frame.detail)
            return self._carry_over(frame, {"decode": (t1 - t0) * 1e3, "total": (t1 - t0) * 1e3})
        if frame.gap:
            log.info("perception: frame at %.3f s: %s", frame.stamp, frame.detail)
        img, p = frame.image, self.config.perception
        robot = None
        if robot_pose is not None:
            pose = np.asarray(robot_pose, dtype=np.float64)
            if pose.shape != (3,) or not np.all(np.isfinite(pose)):
                raise InputError(f"robot_pose must be finite (x, y, yaw), got {robot_pose!r}")
            fp, m = self.config.footprint, p.robot_mask_margin
            robot = robot_image_mask(self.camera, tuple(pose), fp.length * m, fp.width * m, p.robot_height,
                                     img.shape[:2], self.scale)
        if self.segmenter is None:
            self.segmenter = self._make_segmenter(img)
        score = self.segmenter.score(img)
        blobs = extract_blobs(score, self.segmenter.threshold, robot, self.min_area, p.max_obstacles)
        refined = refine_blobs(img, blobs, self.segmenter.background) if p.refine_edges else _unrefined(blobs)
        coverage = np.zeros(img.shape[:2], np.uint8)
        for r in refined:
            h, w = r.coverage.shape
            patch = coverage[r.y0:r.y0 + h, r.x0:r.x0 + w]
            np.maximum(patch, np.round(r.coverage * 255.0).astype(np.uint8), out=patch)
        self.segmenter.update(img, coverage >= 128, robot)
        t2 = time.perf_counter()
        softs, centroids = self._measure(refined, img.shape[:2])
        t3 = time.perf_counter()
        self._update_tracks(frame.stamp, softs, centroids, [r.blob.occluded for r in refined])
        t4 = time.perf_counter()
        timings = {"decode": (t1 - t0) * 1e3, "segment": (t2 - t1) * 1e3, "grid": (t3 - t2) * 1e3,
                   "flow": (t4 - t3) * 1e3, "total": (t4 - t0) * 1e3}
        return self._result(frame, coverage, timings)

    def _measure(self, refined: list[RefinedBlob], shape: tuple[int, int]
                 ) -> tuple[list[NDArray[np.uint8]], NDArray[np.float64]]:
        """Soft grid (uint8 (rows, cols) coverage) and floor centroid (2,) [m] of every blob."""
        softs = []
        for r in refined:
            h, w = r.coverage.shape
            m = np.zeros(shape, np.uint8)
            m[r.y0:r.y0 + h, r.x0:r.x0 + w] = np.round(r.coverage * 255.0).astype(np.uint8)
            softs.append(self.warp.soft(m))
        if not refined:
            return softs, np.zeros((0, 2))
        px = to_full(np.array([r.centroid for r in refined]), self.scale)
        return softs, self.camera.pixel_to_floor(px, height=self.config.perception.obstacle_height)

    def _update_tracks(self, t: float, softs: list[NDArray[np.uint8]], centroids: NDArray[np.float64],
                       occluded: list[bool]) -> None:
        """Match blobs to tracks; update each matched track's filters with its blob.

        A blob touching the robot mask may be partly hidden: its centroid and mask would
        drag both velocity estimates. A track with an established velocity (>= 3 full
        views) then takes the centroid as a weak measurement (``perception.occluded_pos_std``),
        skips the flow, and adds the visible part to its predicted layer.
        """
        p = self.config.perception
        pred = np.array([tr.kf.predict(t) for tr in self.tracks]).reshape(-1, 2)
        pairs = associate(pred, centroids, p.track_gate_m)
        matched_tracks = {i for i, _ in pairs}
        matched_blobs = {j for _, j in pairs}
        for i, j in pairs:
            tr = self.tracks[i]
            tr.missed = 0
            if occluded[j] and tr.views >= 3:
                tr.partial = softs[j]
                tr.kf.update(t, centroids[j], pos_std=p.occluded_pos_std)
                tr.flow.forget()
                continue
            tr.kf.update(t, centroids[j])
            tr.flow.update(t, softs[j])
            tr.soft, tr.centroid, tr.partial = softs[j], centroids[j], None
            tr.views += 1
        kept = []
        for i, tr in enumerate(self.tracks):
            if i not in matched_tracks:
                tr.missed += 1
            if tr.missed <= p.track_max_missed:
                kept.append(tr)
        for j in range(len(centroids)):
            if j in matched_blobs or len(kept) >= p.max_obstacles:
                continue
            tr = Track(self._next_id, ConstantVelocityKF(p.kf_accel_std, p.kf_pos_std),
                       FlowVelocity(self.grid.resolution, p.flow_lowpass_s), softs[j], centroids[j])
            tr.kf.update(t, centroids[j])
            tr.flow.update(t, softs[j])
            self._next_id += 1
            kept.append(tr)
        self.tracks = sorted(kept, key=lambda tr: tr.id)

    @staticmethod
    def _coasting(tr: Track) -> bool:
        return tr.missed > 0 or tr.partial is not None

    def _layer(self, tr: Track, t: float) -> NDArray[np.bool_]:
        """The track's layer at time t: its latest full view, moved by the Kalman prediction
        when it is unseen or partly hidden (plus the visible part)."""
        if not self._coasting(tr):
            return tr.soft >= 128
        shift = (tr.kf.predict(t) - tr.centroid) / self.grid.resolution
        m = np.float32([[1, 0, shift[0]], [0, 1, -shift[1]]])
        moved = cv2.warpAffine(tr.soft, m, self.grid.shape[::-1], flags=cv2.INTER_LINEAR)
        return (moved >= 128) | (tr.partial >= 128) if tr.partial is not None else moved >= 128

    def _result(self, frame: Frame, coverage: NDArray[np.uint8], timings: dict[str, float]) -> PerceptionResult:
        tracks = self.tracks
        n = len(tracks)
        vf = np.zeros((n, 2))
        valid = np.zeros(n, bool)
        for k, tr in enumerate(tracks):
            if tr.flow.velocity is not None:
                vf[k], valid[k] = tr.flow.velocity, True
        res = PerceptionResult(
            stamp=frame.stamp,
            ok=frame.status in (FrameStatus.OK, FrameStatus.DROPPED),
            gap=frame.gap,
            status=frame.status.value,
            detail=frame.detail,
            dropped_frames=frame.dropped,
            age_s=0.0,
            static_occupancy=self.static_occupancy,
            dynamic_layers=[self._layer(tr, frame.stamp) for tr in tracks],
            track_ids=np.array([tr.id for tr in tracks], dtype=np.int64),
            centroids=np.array([tr.kf.predict(frame.stamp) if self._coasting(tr) else tr.centroid
                                for tr in tracks]).reshape(n, 2),
            velocities_flow=vf,
            flow_valid=valid,
            velocities_kf=np.array([tr.kf.velocity for tr in tracks]).reshape(n, 2),
            image_coverage=coverage,
            timings_ms=timings,
        )
        self._last = res
        return res

    def _carry_over(self, frame: Frame, timings: dict[str, float]) -> PerceptionResult:
        """Result for an unusable frame: the last known obstacles, flagged not ok."""
        last = self._last
        empty = np.zeros((0, 2))
        base = dict(
            stamp=frame.stamp, ok=False, gap=True, status=frame.status.value, detail=frame.detail,
            dropped_frames=frame.dropped, static_occupancy=self.static_occupancy, image_coverage=None, timings_ms=timings,
        )
        if last is None:
            return PerceptionResult(**base, age_s=float("inf"), dynamic_layers=[], track_ids=np.zeros(0, np.int64),
                                    centroids=empty, velocities_flow=empty, flow_valid=np.zeros(0, bool),
                                    velocities_kf=empty)
        age = frame.stamp - last.stamp
        return PerceptionResult(
            **base, age_s=age if math.isfinite(age) and age > 0 else 0.0,
            dynamic_layers=last.dynamic_layers, track_ids=last.track_ids, centroids=last.centroids,
            velocities_flow=last.velocities_flow, flow_valid=last.flow_valid, velocities_kf=last.velocities_kf,
        )
