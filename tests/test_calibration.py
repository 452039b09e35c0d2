"""The footprint calibration's objective (benchmarks/calibration/calibrate_footprint.py), by hand."""

import numpy as np
import pytest
import torch

from benchmarks.calibration import calibrate_footprint as cf
from cpp_rl.contact.footprint import FootprintParams


def test_objective_penalises_the_area_ratio_beyond_its_tolerance():
    iou, ratio = torch.tensor([0.8, 0.6]), torch.tensor([1.1, 1.1])
    assert cf.objective(iou, ratio, 0.03) == pytest.approx(0.7 - 2.0 * 0.07)
    assert cf.objective(iou, ratio, 0.1) == pytest.approx(0.7)
    assert cf.objective(iou, torch.tensor([0.9, 0.9]), 0.05) == pytest.approx(0.7 - 2.0 * 0.05)
    assert cf.RATIO_WEIGHT == 2.0


def test_the_ratio_tolerance_decides_between_iou_and_area():
    """One flat pose: pixels every 2 mm (odd mm, so none lies on an edge), the sponge's 10 x 6 cm
    rectangle, and MuJoCo's patch = that rectangle plus one outside column on each side (at
    x = +-71 mm). Margin 0: IoU 1500 / 1560, area ratio the same (too small); margin 2 mm adds
    the columns at +-51 mm: area ratio exactly 1, IoU 1500 / 1620. With no tolerance the
    penalty 2 * 60 / 1560 outweighs the IoU's loss, so the fit takes 2 mm; with a tolerance of
    10 % it keeps 0."""
    xs, ys = np.arange(-0.079, 0.08, 0.002), np.arange(-0.039, 0.04, 0.002)
    x, y = (a.ravel() for a in np.meshgrid(xs, ys, indexing="ij"))
    q = torch.tensor(np.stack([x, y, np.zeros_like(x), np.ones_like(x)], -1)[None],
                     dtype=torch.float32)
    valid = torch.ones(q.shape[:2], dtype=torch.bool)
    rect = (np.abs(x) < 0.05) & (np.abs(y) < 0.03)
    ref = torch.tensor(rect | ((np.abs(np.abs(x) - 0.071) < 1e-6) & (np.abs(y) < 0.03)))[None]
    area = torch.ones_like(q[..., 0])
    start = FootprintParams(margin_x=0.0, margin_y=0.0, band_above=0.01, band_below=0.01,
                            min_cos=-1.0, press_depth=0.0, curl=0.0, free_curl=0.0)
    grids = {"margin_x": np.array([0.0, 0.002, 0.004])}
    kw = dict(grids=grids, prefer={}, restarts=0)
    strict, val = cf.fit(q, valid, torch.zeros(1, 1), ref, area, (0.1, 0.06, 0.02), start,
                         ratio_tol=0.0, **kw)
    assert strict.margin_x == pytest.approx(0.002)
    assert val == pytest.approx(1500 / 1620)
    loose, val = cf.fit(q, valid, torch.zeros(1, 1), ref, area, (0.1, 0.06, 0.02), start,
                        ratio_tol=0.1, **kw)
    assert loose.margin_x == 0.0
    assert val == pytest.approx(1500 / 1560)
