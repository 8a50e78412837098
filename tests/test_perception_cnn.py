"""CNN segmenter: shipped weights, accuracy in the pipeline, the training script works."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from _perception_synth import measure_run
from go2_safety.errors import ConfigError
from perception.segmentation.cnn import CnnSegmenter

WEIGHTS = Path(__file__).resolve().parents[1] / "data" / "models" / "segnet.pt"


def test_shipped_weights_are_small_and_load():
    assert WEIGHTS.is_file() and WEIGHTS.stat().st_size <= 2 * 1024 * 1024
    seg = CnnSegmenter.load(WEIGHTS)
    score = seg.score(np.full((240, 320, 3), 120, np.uint8))
    assert score.shape == (240, 320) and score.dtype == np.uint8
    assert score.max() < 128  # an empty grey floor is not an obstacle


@pytest.mark.parametrize("speed", [2.0, 6.0])
def test_cnn_segmenter_meets_the_issue_targets(speed):
    ious, pos, vflow, vkf = measure_run("cnn", speed, cnn_weights=str(WEIGHTS))
    assert ious.min() >= 0.9, ious.min()
    assert pos.max() <= 0.02, pos.max()
    assert max(vflow.max(), vkf.max()) <= 0.10


def test_training_reduces_the_loss():
    from perception.segmentation.train_cnn import render_dataset, train

    images, targets = render_dataset(12, seed=5)
    assert images.shape == (12, 120, 160, 3) and targets.shape == (12, 120, 160)
    assert targets.max() > 0.9  # some frames show the ball
    _, losses = train(images, targets, steps=40, batch=8, seed=0)
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:5])


def test_missing_or_wrong_weights_are_named(tmp_path):
    with pytest.raises(ConfigError, match="train_cnn"):
        CnnSegmenter.load(tmp_path / "none.pt")
    import torch

    bad = tmp_path / "bad.pt"
    torch.save({"state_dict": {"x": torch.zeros(1)}}, bad)
    with pytest.raises(ConfigError, match="SegNet"):
        CnnSegmenter.load(bad)
