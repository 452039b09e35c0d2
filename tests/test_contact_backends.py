"""One contract for every registered contact backend (:func:`cpp_rl.contact.known_backends`).

Each backend is built by :func:`cpp_rl.contact.make_backend` on the same small object (the
procedural 20 cm plate at R = 64; the flex tables on a coarse lattice, so that they build in
seconds) and held to the same specs: (N, R, R) bool masks of valid pixels only; a still press
on the flat plate covers about the sponge's bottom, centred on the contact point; resetting
some env slots leaves the others' state alone (a stateless backend: a subset of poses presses
as in the whole batch); a pose that is not finite is a clear error and writes nothing.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cpp_rl.contact import ContactBackend, known_backends, make_backend
from cpp_rl.errors import ConfigError, CppRLError
from tests.conftest import compose_cfg, geometry

R = 64
OVERRIDES = ("object=plate", f"uv.resolution={R}", "contact.flex.table_stride=8",
             "contact.flex.table_headings=8")
# four poses well inside the plate (the sponge's rectangle stays on it)
POSES = torch.tensor([[0.0, 0.0, 0.0], [0.15, -0.1, 0.7], [-0.1, 0.15, 2.2],
                      [0.1, 0.1, -1.3]], dtype=torch.float32)
STEP = torch.tensor([0.05, 0.0, 0.2])  # a step on from each pose


def build(name: str, n: int = len(POSES)) -> ContactBackend:
    """Backend ``name`` on the plate with ``n`` env slots, as the coverage env builds it."""
    cfg = compose_cfg(*OVERRIDES, f"contact={name}")
    return make_backend(cfg, [geometry("plate", "square", f"uv.resolution={R}")], [0] * n)


def press(backend: ContactBackend, poses: torch.Tensor, slots=None) -> torch.Tensor:
    """The press the env makes at an episode's start: ``reset`` where the backend has it."""
    obj = torch.zeros(len(poses), dtype=torch.long)
    if hasattr(backend, "reset"):
        ids = torch.arange(len(poses)) if slots is None else torch.as_tensor(slots)
        return backend.reset(ids, obj, poses)
    return backend.touched(obj, poses)


def touched(backend: ContactBackend, poses: torch.Tensor) -> torch.Tensor:
    return backend.touched(torch.zeros(len(poses), dtype=torch.long), poses)


@pytest.fixture(scope="module", params=known_backends())
def name(request) -> str:
    return request.param


def test_every_product_is_registered():
    assert {"mujoco", "footprint", "flex", "flex_solve"} <= set(known_backends())
    cfg = compose_cfg("object=plate")
    cfg.contact.backend = "nope"
    with pytest.raises(ConfigError, match="use one of flex, flex_solve, footprint, mujoco"):
        make_backend(cfg, [geometry("plate")])
    with pytest.raises(ConfigError, match="contact.backend='nope'"):
        compose_cfg("contact.backend=nope")


def test_specs_and_valid_pixels(name):
    be = build(name)
    assert isinstance(be, ContactBackend) and be.resolution == R
    valid = torch.as_tensor(geometry("plate", "square", f"uv.resolution={R}").raster.valid)
    for out in (press(be, POSES), touched(be, POSES + STEP)):
        assert out.shape == (len(POSES), R, R) and out.dtype == torch.bool
        assert bool(out.any(2).any(1).all())  # every pose touches something
        assert not bool((out & ~valid).any())  # valid pixels only
    if getattr(be, "failures", None) is not None:
        assert not bool(be.failures(len(POSES)).any())


def test_a_press_covers_about_the_footprint(name):
    """Pressed still on the flat plate, the patch is about the sponge's bottom (10.5 x 6.5 cm;
    its free ends lift off: 0.69-0.74 of it in every backend), centred on S."""
    g = geometry("plate", "square", f"uv.resolution={R}")
    cfg = compose_cfg(*OVERRIDES)
    mask = press(build(name, 1), POSES[:1])[0].numpy()
    area = float(g.raster.area[mask].sum())
    assert 0.6 < area / cfg.sponge.bottom_area < 1.1, area / cfg.sponge.bottom_area
    centre = (g.raster.position[mask] * g.raster.area[mask, None]).sum(0) / area
    S = g.uvmap.point(POSES[:1, :2].double().numpy())[0]
    assert np.linalg.norm(centre - S) < 0.01


def test_partial_resets_keep_the_other_slots(name):
    """Resetting slots {1, 3} to new poses: the other slots step on exactly as if nothing had
    happened, the reset ones as if they had started there. A backend without ``reset`` is
    stateless: a subset of the poses presses as in the whole batch."""
    be = build(name)
    if not hasattr(be, "reset"):
        whole = touched(be, POSES)
        assert torch.equal(touched(be, POSES[[1, 3]]), whole[[1, 3]])
        return
    moved = POSES.clone()
    moved[[1, 3]] += torch.tensor([-0.05, 0.05, 1.0])
    press(be, POSES)
    again = press(be, moved[[1, 3]], slots=[1, 3])
    assert again.shape == (2, R, R)
    got = touched(be, POSES + STEP)
    untouched, fresh = build(name), build(name)
    press(untouched, POSES)
    press(fresh, moved)
    keep, reset = touched(untouched, POSES + STEP), touched(fresh, POSES + STEP)
    assert torch.equal(got[[0, 2]], keep[[0, 2]])
    assert torch.equal(got[[1, 3]], reset[[1, 3]])


def test_bad_poses_are_a_clear_error_and_write_nothing(name):
    """A NaN pose (in reset or in a step) raises CppRLError naming it before any slot moves:
    the next step is the one a backend that never saw it makes."""
    be, clean = build(name), build(name)
    press(be, POSES)
    press(clean, POSES)
    bad = POSES.clone()
    bad[2, 1] = float("nan")
    with pytest.raises(CppRLError, match="finite"):
        touched(be, bad)
    with pytest.raises(CppRLError, match="finite"):
        press(be, bad)
    assert torch.equal(touched(be, POSES + STEP), touched(clean, POSES + STEP))
