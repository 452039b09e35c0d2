"""The flex model's batched solve: MuJoCo's elasticity in closed form, the hull grid, a flat
press against the single-press reference (benchmarks/research/quasistatic.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from benchmarks.research.quasistatic import QuasiStaticSponge
from cpp_rl.config import SpongeConfig
from cpp_rl.contact.flex.model import FlexModel, HullSurface
from cpp_rl.contact.flex.solve import (
    BatchedSponge,
    FlexElasticity,
    HullGrid,
    centre_gradients,
    polar_rotation,
)
from tests.test_flex_model import cube


@pytest.fixture(scope="module")
def reference() -> QuasiStaticSponge:
    return QuasiStaticSponge(SpongeConfig())


@pytest.fixture(scope="module")
def flex() -> FlexModel:
    return FlexModel(SpongeConfig())


@pytest.fixture(scope="module")
def batched() -> BatchedSponge:
    return BatchedSponge(SpongeConfig())


def test_centre_gradients_by_hand():
    size = [0.1, 0.05, 0.02]
    g1 = centre_gradients(1, size)
    # trilinear: node (1, 0, 0) has N = s (1 - t)(1 - r); d/dx at the centre = 1/4 / 0.1
    assert g1[4] == pytest.approx([2.5, -5.0, -12.5])
    for order in (1, 2):
        g = centre_gradients(order, size)
        k = order + 1
        axes = [np.linspace(-0.5, 0.5, k) * s for s in size]
        x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        np.testing.assert_allclose(x.T @ g, np.eye(3), atol=1e-12)  # F = I at rest
        np.testing.assert_allclose(g.sum(0), 0.0, atol=1e-9)  # a translation does not strain


def test_polar_rotation_recovers_the_rotation():
    a = 0.7
    R = torch.tensor([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]],
                     dtype=torch.float64)
    S = torch.tensor([[2.0, 0.3, 0], [0.3, 1.0, 0.1], [0, 0.1, 0.5]], dtype=torch.float64)
    got = polar_rotation(torch.stack([R @ S, R]))
    torch.testing.assert_close(got, torch.stack([R, R]))
    flip = polar_rotation(torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)))
    assert torch.linalg.det(flip) == pytest.approx(1.0)  # a proper rotation, never a mirror


def test_closed_form_elasticity_is_mujocos(flex):
    """The corotational closed form against MuJoCo's own qfrc_passive, from small strains to a
    turned and strongly bent flex."""
    el = FlexElasticity.of_model(flex.physics.model, flex.spec)
    rng = np.random.default_rng(1)
    for trial in range(5):
        a = rng.uniform(-0.4, 0.4)
        turn = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        x = flex.rest @ turn.T + rng.normal(scale=0.0015 * (trial + 1), size=flex.rest.shape)
        x[flex.pinned] = flex.rest[flex.pinned]
        want = flex.elastic(x)[flex.free]
        got = el.force(torch.as_tensor(x)[None])[0].numpy()[flex.free]
        assert np.abs(got - want).max() < 1e-7 * np.abs(want).max()
    # the exact Jacobian (the rotation's turn included) against MuJoCo's force differences
    # at the last, turned and bent, state; holding the rotation is 9 % off there
    X = torch.as_tensor(x)[None]
    J = el.jacobian(X, el.rotation(X), torch.as_tensor(flex.dofs))[0].numpy()
    fd = flex.elastic_jacobian(x, flex.elastic(x), eps=1e-7)
    assert np.abs(J - fd).max() < 1e-4 * np.abs(fd).max()


def test_hull_grid_by_hand():
    box = HullSurface.from_hulls([cube([-0.05, -0.05, -0.05], [0.05, 0.05, 0.0])])
    grid = HullGrid.from_surface(box, h=0.002)
    # over the top face the distance is the height: linear, so trilinear is exact off-grid
    pts = torch.tensor([[0.0123, -0.0071, 0.0031], [0.001, 0.002, -0.0042],
                        [0.0, 0.0, 1.0]], dtype=torch.float64)
    sd, grad = grid.lookup(pts)
    torch.testing.assert_close(sd[:2], torch.tensor([0.0031, -0.0042], dtype=torch.float64))
    torch.testing.assert_close(grad[:2], torch.tensor([[0, 0, 1.0]] * 2, dtype=torch.float64))
    assert sd[2] == pytest.approx(grid.reach)  # outside the grid
    with pytest.raises(ValueError, match="spacing"):
        HullGrid.from_surface(box, h=0.0)


def test_batched_flat_press_agrees_with_the_reference(reference, batched):
    """The handle 3 mm lower than the rest bottom over a flat slab, solved by both models:
    the same seated middle and lifted ends, node for node; every press of the batch alike."""
    height, press = 0.02, 0.003
    top = height + reference.spec.radius - press
    slab = HullSurface.from_hulls([cube([-0.2, -0.2, top], [0.2, 0.2, top + 0.05])])
    want = reference.press(slab, np.array([0.0, 0.0, 9.81]), approach=0.02)
    grid = HullGrid.from_surface(slab, h=0.002)
    B = 3
    eye = torch.eye(3, dtype=torch.float64).expand(B, 3, 3)
    got = batched.press(grid, torch.zeros(B, 3, dtype=torch.float64), eye,
                        torch.tensor([[0.0, 0.0, 9.81]] * B, dtype=torch.float64),
                        approach=0.02)
    assert float(got.residual.max()) < 1e-3
    np.testing.assert_allclose(got.nodes[0].numpy(), want.nodes, atol=2e-5)
    torch.testing.assert_close(got.nodes[1:], got.nodes[:1].expand(B - 1, -1, -1))
    pts, on = batched.contacts(got, margin=0.002)
    np.testing.assert_array_equal(on[0].numpy(), want.gap < 0.002)
    np.testing.assert_allclose(pts[0][on[0]].numpy(),
                               reference.contacts(want, slab, 0.002, "vertices"), atol=2e-5)
