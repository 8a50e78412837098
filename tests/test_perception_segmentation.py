"""Blob extraction and colour unmixing against hand-made images with known answers."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from go2_safety.errors import InputError
from perception.segmentation.blobs import extract_blobs, refine_blobs, unmix_coverage
from perception.segmentation.prompt import PromptSegmenter


def test_unmixing_recovers_the_coverage_of_a_shaded_mixture():
    rng = np.random.default_rng(0)
    obstacle = np.array([40.0, 40.0, 215.0], np.float32)
    floor = np.array([150.0, 128.0, 112.0], np.float32)
    c = rng.uniform(0, 1, 200).astype(np.float32)
    shade = rng.uniform(0.5, 1.0, 200).astype(np.float32)  # a ball's darker rim
    pixels = (c * shade)[:, None] * obstacle + (1 - c)[:, None] * floor
    np.testing.assert_allclose(unmix_coverage(pixels, obstacle, floor), c, atol=1e-4)


def test_blobs_are_sorted_filtered_and_the_excluded_region_removed():
    score = np.zeros((100, 120), np.uint8)
    cv2.circle(score, (30, 30), 10, 255, -1)   # big
    cv2.circle(score, (90, 70), 5, 255, -1)    # small
    cv2.circle(score, (90, 20), 1, 255, -1)    # speck: below min_area
    cv2.rectangle(score, (40, 60), (60, 90), 255, -1)
    exclude = np.zeros(score.shape, bool)
    exclude[55:95, 35:65] = True  # the rectangle is "the robot"
    blobs = extract_blobs(score, 128, exclude, min_area=20, max_blobs=4)
    assert [round(b.centroid[0]) for b in blobs] == [30, 90]
    assert blobs[0].area > blobs[1].area and not blobs[0].occluded
    assert len(extract_blobs(score, 128, exclude, min_area=20, max_blobs=1)) == 1
    # a blob within 2 px of the excluded region is flagged as possibly hidden
    exclude2 = np.zeros(score.shape, bool)
    exclude2[:, 96:] = True
    assert [b.occluded for b in extract_blobs(score, 128, exclude2, min_area=20)] == [False, False, True]


def test_refined_centroid_of_an_antialiased_disk_is_subpixel():
    ss = 8  # supersampled disk: exact coverage per pixel
    big = np.zeros((60 * ss, 80 * ss), np.uint8)
    cx, cy, r = 37.3, 28.6, 6.2
    cv2.circle(big, (int((cx + 0.5) * ss), int((cy + 0.5) * ss)), int(r * ss), 255, -1)
    cov = cv2.resize(big.astype(np.float32) / 255, (80, 60), interpolation=cv2.INTER_AREA)
    obstacle, floor = np.array([40, 40, 215], np.float32), np.array([150, 128, 112], np.float32)
    img = np.round(cov[..., None] * obstacle + (1 - cov[..., None]) * floor).astype(np.uint8)
    score = (cov >= 0.5).astype(np.uint8) * 255
    (blob,) = refine_blobs(img, extract_blobs(score, 128, None, 5, 4))
    assert abs(blob.centroid[0] - cx) < 0.1 and abs(blob.centroid[1] - cy) < 0.1
    assert abs(blob.coverage.sum() - cov.sum()) / cov.sum() < 0.03


def test_prompt_segmenter_learns_the_clicked_colour():
    img = np.full((60, 80, 3), (150, 128, 112), np.uint8)
    cv2.circle(img, (20, 20), 8, (40, 40, 215), -1)   # red ball (clicked)
    cv2.circle(img, (60, 40), 8, (200, 60, 40), -1)   # blue thing (negative)
    seg = PromptSegmenter(img, [(20, 20)], [(60, 40)], radius=3)
    s = seg.score(img)
    assert s[20, 20] >= 200 and s[40, 60] < 50 and s[5, 70] < 50
    with pytest.raises(InputError, match="positive prompt"):
        PromptSegmenter(img, [])
    with pytest.raises(InputError, match="outside"):
        PromptSegmenter(img, [(100, 5)])
