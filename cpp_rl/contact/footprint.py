"""Batched geometric contact model: the pressed sponge's footprint on UV rasters (torch).

A pixel of an object's UV raster is touched by the sponge pressed at a UV pose ``(u, v, h)`` if
its surface point, in the tool frame of that pose (:func:`cpp_rl.geometry.frames.tool_frames`:
x along the long edge, y along the motion, z into the surface, origin at the contact point
S(u, v)),

- lies inside the sponge's rectangle: ``|x'| <= L/2 + margin_x`` and ``|y| <= W/2 + margin_y``
  with ``x' = x - sag * g_x``, where ``g_x`` is the component of gravity's direction (world -z)
  along the tool's x (the MuJoCo sponge, held along the middle of its long edge, sags
  downhill);
- lies near the pressed bottom: the bottom sits ``press_depth - retreat`` into the surface at
  the centre and curls up towards the free ends by ``c * x'^2``; the pixel's height above it,
  ``press_depth - retreat - z - c * x'^2``, is in ``[-band_below, band_above]`` (a concave
  surface rises into the compressed, bending sponge and is touched; on a flat one the curled
  ends are not; a wall far above the sponge, or a surface falling away below it, is not).
  ``retreat`` is the simulation's press-limit back-off (:func:`press_retreat`, 0 without a
  limit) and the curl ``c = curl + free_curl * max(0, 1 - retreat / free_curl_span)``
  (:meth:`FootprintParams.curl_at`: the free ends lift unless the press backs off);
- faces the sponge: ``n_pixel . n_tool >= min_cos``;
- is valid (in the UV domain).

The pose quantities are sampled on the raster itself: S and the normal bilinearly between pixel
centres (the normal renormalised), the Jacobian dS/d(u, v) at the nearest pixel; the heading's
3D direction is ``J (cos h, sin h)`` projected onto the tangent plane, as in ``tool_frames``.
With ``normal_radius`` > 0 the tool is seated as in the simulation: z is minus the mean normal
within that radius (sampled at the pixel centres and interpolated the same way) and y the
heading direction projected onto the seated plane.

Each pose becomes a (4, 6) matrix ``A`` and offset ``b`` acting on the per-pixel features
``f = [S_pixel, n_pixel]`` so that, with ``q = A f - b`` and the curl added to the height row
(``q_2 += k q_0^2``), the four tests read ``max |q| <= 1`` (invalid pixels carry a far-away
position). Three exact evaluations, picked per call (``mode="auto"``):

- ``block``: the raster cut into 8 x 8 pixel blocks; a block is evaluated only if its bounding
  sphere (around its valid pixels' mean position) can reach the pose's rectangle and height band
  (a conservative test on the block centre's tool-frame coordinates, with a 1e-3 slack far above
  float32 rounding), so the result equals the dense one while evaluating about the footprint's
  own area. :meth:`FootprintContact.touched_blocks` returns the touched blocks themselves (the
  coverage environment uses them for its incremental updates and can skip finished blocks);
- ``dense``: one GEMM per object present and chunk of poses over the whole raster (fastest when
  the sponge is large against the object, as on the SPONGE bowls);
- ``window``: only a square UV window around each pose, gathered by index arithmetic, batched
  with ``bmm``. The window's side is computed once per object (:func:`safe_window`) so that it
  holds every pixel that can be touched; it pays off on objects much larger than the sponge.

:meth:`FootprintContact.touched_reference` is the plain float64 full-raster evaluation. On the
CPU the frames, operators, press-limit search and block evaluation run in fused numba kernels
(:mod:`cpp_rl.kernels`; ``FootprintContact.kernel``, off with ``CPP_RL_NUMBA=0``), with the same
results as the torch code (tested).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import math
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch

from cpp_rl import kernels
from cpp_rl.errors import CppRLError
from cpp_rl.geometry.raster import UVRaster, pixel_centers
from cpp_rl.geometry.uv import UVMap

if TYPE_CHECKING:
    from cpp_rl.contact import BlockState

_FAR = 1e9  # position (m) given to invalid pixels in the fast features: never inside
_COS_SLACK = 1e-3  # the normal cosine test is min_cos <= cos <= 1 + slack (float rounding)
WINDOW_COST = 5.0  # a gathered window pixel costs about this many dense GEMM pixels
BLOCK = 8  # side (pixels) of the blocks of the block evaluation: one int64 word per block row
BLOCK_COST = 2.0  # an evaluated block pixel costs about this many dense GEMM pixels (measured)
_BLOCK_SLACK = 1e-3  # slack of the block culling test (normalised units; float32 error ~1e-6)


@dataclass(frozen=True)
class FootprintParams:
    """Parameters of the footprint model (metres; defaults calibrated against the MuJoCo
    still press by ``benchmarks/calibration/calibrate_footprint.py``).

    Attributes
    ----------
    margin_x : float
        Added to the half long edge (tool x).
    margin_y : float
        Added to the half short edge (tool y, the motion direction).
    band_above : float
        Largest height of a touched pixel above the pressed bottom plane (towards the tool).
    band_below : float
        Largest depth of a touched pixel below the pressed bottom plane.
    min_cos : float
        Smallest cosine between the pixel's normal and the surface normal at the contact point.
    press_depth : float
        How far the bottom plane sits into the surface (``contact.press_depth``).
    sag : float
        Shift of the rectangle's centre along the tool x per unit of the gravity direction's
        component along the tool x (m): the pressed sponge's free ends sag downhill.
    curl : float
        Upward bend of the pressed bottom along the long edge, 1/m: ``curl * x'^2`` metres at
        ``x'`` from the centre (the sponge is held along its middle only; its ends lift when
        > 0, hang when < 0).
    max_compression : float
        The simulation's press limit (``contact.max_compression``; 0: off): the bottom plane
        backs off (:func:`press_retreat`) so that no surface point under the sponge's nominal
        rectangle stands more than this above it, as the MuJoCo task presses.
        :meth:`FootprintContact.from_config` (what the environments use) takes it, the press
        depth and the seated tool from the contact config; the other defaults were fitted with
        them (what the limit costs in contact speed: ``press_limit_cost`` of
        benchmarks/speed/throughput.py).
    free_curl : float
        Extra curl (1/m) of the free ends where the press does not back off, fading out
        linearly as the back-off grows to ``free_curl_span`` (m): the curl at a pose is
        ``curl + free_curl * max(0, 1 - retreat / free_curl_span)``. The MuJoCo sponge's ends
        lift off a flat surface (its outer vertex columns do not touch a plate), while under a
        limited press the highest point, often an end on a wall, carries the press.
    free_curl_span : float
        Metres, > 0.
    """

    margin_x: float = 0.005
    margin_y: float = 0.001
    band_above: float = 0.025
    band_below: float = 0.002
    min_cos: float = 0.2
    press_depth: float = 0.003
    sag: float = 0.0
    curl: float = -1.0
    max_compression: float = 0.0
    free_curl: float = 5.0
    free_curl_span: float = 0.005

    def __post_init__(self) -> None:
        values = self.as_dict()
        if not all(math.isfinite(v) for v in values.values()):
            raise CppRLError(f"FootprintParams must be finite, got {values}")
        if self.band_above + self.band_below <= 0:
            raise CppRLError(f"FootprintParams: band_above + band_below must be > 0, got "
                             f"{self.band_above} + {self.band_below}")
        if not -1.0 <= self.min_cos <= 1.0:
            raise CppRLError(f"FootprintParams: min_cos must be in [-1, 1], got {self.min_cos}")
        if self.free_curl_span <= 0:
            raise CppRLError(f"FootprintParams: free_curl_span must be > 0 metres, got "
                             f"{self.free_curl_span}")

    def curl_at(self, retreat: torch.Tensor | float = 0.0) -> torch.Tensor | float:
        """The bottom's curl (1/m) at a pose whose press backs off by ``retreat`` (m)."""
        fade = 1.0 - retreat / self.free_curl_span
        fade = fade.clamp(0.0, 1.0) if torch.is_tensor(fade) else min(max(fade, 0.0), 1.0)
        return self.curl + self.free_curl * fade

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}


# The parameters for the simulation's force press (contact.press=force), fitted by
# benchmarks/calibration/calibrate_footprint.py against its MuJoCo still presses; press_depth
# and max_compression stand for where the force balance leaves the sponge's bottom.
FORCE_PRESS_PARAMS = FootprintParams(margin_x=0.003, margin_y=0.0, band_above=0.03,
                                     band_below=0.002, min_cos=0.4, press_depth=0.0, sag=0.0075,
                                     curl=1.5, max_compression=0.0, free_curl=0.0,
                                     free_curl_span=0.005)


def half_extent(sponge_size: Sequence[float], params: FootprintParams) -> tuple[float, float]:
    """Half sides (m) of the touched rectangle along the tool's x (long edge) and y."""
    return (0.5 * float(sponge_size[0]) + params.margin_x,
            0.5 * float(sponge_size[1]) + params.margin_y)


def reach(sponge_size: Sequence[float], params: FootprintParams) -> float:
    """Largest 3D distance (m) from the contact point to a pixel the model can mark touched."""
    hx, hy = half_extent(sponge_size, params)
    hx += abs(params.sag)
    # The press limit raises the bottom by at most the rise under the sponge (bounded here by
    # its long edge: steeper rises fold any sponge).
    back = float(sponge_size[0]) if params.max_compression > 0 else 0.0
    z_max = 0.0
    for curl in (params.curl, params.curl + params.free_curl):  # the curl's extremes
        lift = curl * hx * hx  # the bottom's bend at the rectangle's ends
        z_max = max(z_max, abs(params.press_depth - back - params.band_above + min(-lift, 0.0)),
                    abs(params.press_depth + params.band_below + max(-lift, 0.0)))
    return math.sqrt(max(hx, 0.0) ** 2 + max(hy, 0.0) ** 2 + z_max ** 2)


def _retreat_ball(sponge_size: Sequence[float]) -> float:
    """Radius (m) around S of the pixels the press limit looks at, as the task: the nominal
    rectangle's half diagonal (+ 1 mm)."""
    return math.hypot(0.5 * float(sponge_size[0]), 0.5 * float(sponge_size[1])) + 1e-3


def _back_off(rise: torch.Tensor, params: FootprintParams) -> torch.Tensor:
    """The press limit's back-off from the rise (m) of the highest point under the sponge:
    that point pressed at most ``max_compression``, never backing off by more than the rise."""
    return torch.minimum((rise + params.press_depth - params.max_compression).clamp_min(0.0),
                         rise)


def press_retreat(q: torch.Tensor, valid: torch.Tensor, sponge_size: Sequence[float],
                  params: FootprintParams) -> torch.Tensor:
    """How far the pressed bottom plane backs off along the tool z at each pose (m), as the
    MuJoCo task's press limit does (:meth:`cpp_rl.sim.wiping.WipingTask.press_retreat`): the
    highest surface point under the sponge's nominal rectangle and within its half diagonal of
    the contact point (``rise`` above it) is pressed at most ``max_compression``, and the press
    never backs off by more than ``rise`` (the highest point keeps the commanded
    ``press_depth``).

    Parameters
    ----------
    q : (N, M, 4) float
        Tool-frame coordinates of M pixels per pose (:func:`footprint_mask`).
    valid : (N, M) bool
    sponge_size : (3,) float
    params : FootprintParams

    Returns
    -------
    (N,) float, 0 where the limit is off or the surface under the sponge is flat or convex.
    """
    n = q.shape[0]
    if params.max_compression <= 0:
        return torch.zeros(n, dtype=q.dtype, device=q.device)
    hx, hy = 0.5 * float(sponge_size[0]), 0.5 * float(sponge_size[1])
    # As the task: the pixels within the rectangle's half diagonal (3D) of S, inside it in xy
    # (a wall that stands over the rectangle farther away, e.g. across a bowl, is not under it).
    ball = _retreat_ball(sponge_size)
    inside = ((q[..., 0].abs() <= hx) & (q[..., 1].abs() <= hy) & valid
              & (q[..., :3].square().sum(-1) <= ball * ball))
    height = torch.where(inside, -q[..., 2], torch.zeros((), dtype=q.dtype, device=q.device))
    rise = height.reshape(n, -1).amax(dim=1).clamp_min(0.0) if height.numel() else \
        torch.zeros(n, dtype=q.dtype, device=q.device)
    return _back_off(rise, params)


def footprint_mask(q: torch.Tensor, valid: torch.Tensor, half: tuple[float, float],
                   params: FootprintParams, down_x: torch.Tensor | float = 0.0,
                   retreat: torch.Tensor | float = 0.0) -> torch.Tensor:
    """Classify pixels from their tool-frame coordinates (the model's definition).

    Parameters
    ----------
    q : (..., 4) float
        Per pixel: tool-frame x, y, z (z into the surface; metres, origin at S) and the cosine
        between the pixel's normal and the tool normal.
    valid : (...) bool
    half : (hx, hy)
        Half sides of the rectangle (:func:`half_extent`), metres.
    params : FootprintParams
    down_x : float or tensor broadcastable to ``q[..., 0]``
        Gravity's direction (world -z) dotted with the tool x of each pose.
    retreat : float or tensor broadcastable to ``q[..., 0]``
        The press limit's back-off (:func:`press_retreat`), metres.

    Returns
    -------
    (...) bool
    """
    x = q[..., 0] - params.sag * down_x
    height = (params.press_depth - retreat - q[..., 2]
              - params.curl_at(retreat) * x * x)  # above the pressed bottom
    return ((x.abs() <= half[0]) & (q[..., 1].abs() <= half[1])
            & (height <= params.band_above) & (height >= -params.band_below)
            & (q[..., 3] >= params.min_cos) & (q[..., 3] <= 1.0 + _COS_SLACK) & valid)


def _pixel_jacobians(raster: UVRaster, uvmap: UVMap) -> np.ndarray:
    """dS/d(u, v) (R, R, 3, 2) of every pixel: the face under its centre, clamped into the
    domain for invalid pixels."""
    face = raster.face.copy()
    bad = face < 0
    if bad.any():
        face[bad], _, _ = uvmap.locate(pixel_centers(raster.resolution)[bad])
    return uvmap.face_jacobians[face]


def _pixel_seated_normals(raster: UVRaster, uvmap: UVMap, radius: float) -> np.ndarray:
    """The seated normals (:func:`cpp_rl.geometry.frames.seated_normals`) at every pixel centre
    (R, R, 3); invalid pixels keep their point normal."""
    from cpp_rl.geometry.frames import seated_normals

    # A few seconds on a dense mesh (hundreds of faces within 4 cm of each pixel): memoised on
    # the map's own cache of derived data, so every backend over the same object shares it.
    key = ("seat_pixels", raster.resolution, float(radius),
           hashlib.sha1(np.asarray(raster.valid).tobytes()).hexdigest())

    def build() -> np.ndarray:
        out = np.array(raster.normal, np.float64, copy=True)
        if raster.valid.any():
            out[raster.valid] = seated_normals(
                uvmap, pixel_centers(raster.resolution)[raster.valid], radius)
        return out

    return uvmap.cached(key, build)


_WINDOWS: dict[tuple, int] = {}


def safe_window(raster: UVRaster, radius: float, stride: int = 4) -> int:
    """Side (pixels, odd, at most R) of a square UV window, centred on a pose's pixel, that
    holds every valid pixel within 3D distance ``radius`` (m) of the pose's contact point.

    Poses are sampled at every ``stride``-th pixel centre; each sample's radius grows by the
    largest 3D step between adjacent pixels in its neighbourhood times ``stride``, so that the
    poses between samples (and the bilinear contact point) are covered too. Results are
    memoised on the raster's content.
    """
    R = raster.resolution
    pos = np.asarray(raster.position, np.float64)
    key = (hashlib.sha1(pos.tobytes() + np.asarray(raster.valid).tobytes()).hexdigest(),
           float(radius), int(stride))
    if key in _WINDOWS:
        return _WINDOWS[key]
    step = np.zeros((R, R))
    dr = np.linalg.norm(np.diff(pos, axis=0), axis=-1)
    dc = np.linalg.norm(np.diff(pos, axis=1), axis=-1)
    step[1:], step[:-1] = np.maximum(step[1:], dr), np.maximum(step[:-1], dr)
    step[:, 1:], step[:, :-1] = np.maximum(step[:, 1:], dc), np.maximum(step[:, :-1], dc)
    idx = np.unique(np.r_[np.arange(0, R, stride), R - 1])
    pad = np.pad(step, stride, mode="edge")
    local = np.max([pad[stride + idx[:, None] + a, stride + idx[None, :] + b]
                    for a in range(-stride, stride + 1) for b in range(-stride, stride + 1)],
                   axis=0).ravel()
    vi, vj = np.nonzero(raster.valid)
    half = 0
    if len(vi):
        si, sj = np.repeat(idx, len(idx)), np.tile(idx, len(idx))
        # the locally smallest pixels (largest UV windows) first: an early exit once W = R
        order = np.argsort(step[si, sj])
        si, sj, local = si[order], sj[order], local[order]
        target = torch.as_tensor(pos[vi, vj], dtype=torch.float32)
        ti, tj = torch.as_tensor(vi, dtype=torch.int32), torch.as_tensor(vj, dtype=torch.int32)
        centres = torch.as_tensor(pos[si, sj], dtype=torch.float32)
        r = torch.as_tensor(radius + stride * local + 1e-6, dtype=torch.float32)
        si, sj = torch.as_tensor(si, dtype=torch.int32), torch.as_tensor(sj, dtype=torch.int32)
        with _threads(1):
            for s in range(0, len(centres), 256):
                near = torch.cdist(centres[s:s + 256], target) <= r[s:s + 256, None]  # (c, m)
                cheb = torch.maximum((ti[None] - si[s:s + 256, None]).abs(),
                                     (tj[None] - sj[s:s + 256, None]).abs())
                half = max(half, int(torch.where(near, cheb, 0).max()))
                if 2 * half + 1 >= R:
                    break
    half += stride // 2 + 1  # poses between samples; the bilinear cell
    _WINDOWS[key] = w = int(min(2 * half + 1, R))
    return w


@contextlib.contextmanager
def _threads(n: int | None) -> Iterator[None]:
    old = torch.get_num_threads()
    if n is None or n == old:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


class FootprintContact:
    """The footprint model as a :class:`cpp_rl.contact.ContactBackend`.

    Parameters
    ----------
    rasters : list of UVRaster
        One per object, all with the same resolution R.
    uvmaps : list of UVMap
        The objects' UV maps (for the Jacobians of invalid pixels).
    sponge_size : (3,) float
        Long edge, short edge, height, metres.
    params : FootprintParams
    device : str or torch.device
    threads : int or None
        torch intra-op threads inside :meth:`touched` (restored after); None: leave as is.
        One thread is the fastest on 2 shared cores.
    mode : {"auto", "block", "dense", "window"}
        How :meth:`touched` evaluates (the same result): ``auto`` picks the cheaper one per call
        (the fused numba blocks whenever the kernels run; ``block`` needs R to be a multiple
        of 8).
    chunk : int
        Poses per GEMM in the dense evaluation (keeps the intermediates in cache).
    normal_radius : float
        Metres. The tool z is minus the mean surface normal within this radius (the
        simulation's seated tool, ``contact.normal_radius``;
        :func:`cpp_rl.geometry.frames.tool_frames`), sampled at the pixel centres and
        interpolated like the point normal; 0: the point normal (the paper's pose).

    Attributes
    ----------
    resolution : int
    num_objects : int
    windows : (K,) long
        Each object's safe window side (pixels).
    """

    def __init__(self, rasters: Sequence[UVRaster], uvmaps: Sequence[UVMap],
                 sponge_size: Sequence[float] = (0.105, 0.065, 0.02),
                 params: FootprintParams = FootprintParams(), device: str | torch.device = "cpu",
                 threads: int | None = 1, mode: str = "auto", chunk: int = 8,
                 normal_radius: float = 0.0) -> None:
        if len(rasters) == 0 or len(rasters) != len(uvmaps):
            raise CppRLError(f"FootprintContact needs one UV map per raster, got {len(rasters)} "
                             f"rasters and {len(uvmaps)} maps; pass matching non-empty lists")
        res = {r.resolution for r in rasters}
        if len(res) != 1:
            raise CppRLError(f"all rasters must have the same resolution, got {sorted(res)}; "
                             f"build every object with the same uv.resolution")
        if len(sponge_size) != 3 or min(sponge_size) <= 0:
            raise CppRLError(f"sponge_size must be three positive lengths (m), got "
                             f"{list(sponge_size)}")
        if mode not in ("auto", "block", "dense", "window"):
            raise CppRLError(f"unknown footprint mode '{mode}'; use auto, block, dense or window")
        self.resolution = R = res.pop()
        self.num_objects = len(rasters)
        self.sponge_size = tuple(float(s) for s in sponge_size)
        self.params = params
        self.device = torch.device(device)
        self.threads, self.mode, self.chunk = threads, mode, max(1, int(chunk))
        self.kernel = kernels.ENABLED  # the fused numba kernels on the CPU (cpp_rl.kernels)
        self.half = half_extent(self.sponge_size, params)
        if min(self.half) <= 0:
            raise CppRLError(f"FootprintParams margins leave an empty rectangle (half sides "
                             f"{self.half} m); use margins above minus half the sponge's sides")
        # the curl in the normalised coordinates: z' = z + curl x'^2 is q_2 += c q_0^2
        self._curl_scale = self.half[0] ** 2 / (0.5 * (params.band_above + params.band_below))
        pos = np.stack([r.position for r in rasters]).reshape(-1, 3)
        nrm = np.stack([r.normal for r in rasters]).reshape(-1, 3)
        valid = np.stack([r.valid for r in rasters]).ravel()
        jac = np.stack([_pixel_jacobians(r, m) for r, m in zip(rasters, uvmaps)])
        self.normal_radius = float(normal_radius)
        if not (math.isfinite(self.normal_radius) and self.normal_radius >= 0):
            raise CppRLError(f"normal_radius must be >= 0 metres, got {normal_radius}")
        seat = (np.stack([_pixel_seated_normals(r, m, self.normal_radius)
                          for r, m in zip(rasters, uvmaps)]).reshape(-1, 3)
                if self.normal_radius > 0 else None)
        dev = self.device
        f64 = {"dtype": torch.float64, "device": dev}
        self._pos64 = torch.as_tensor(pos, **f64)  # (K*R*R, 3)
        self._nrm64 = torch.as_tensor(nrm, **f64)
        self._jac64 = torch.as_tensor(jac.reshape(-1, 3, 2), **f64)
        self._seat64 = None if seat is None else torch.as_tensor(seat, **f64)
        self._valid = torch.as_tensor(valid, device=dev)
        fast = np.hstack([np.where(valid[:, None], pos, _FAR), np.where(valid[:, None], nrm, 0)])
        self._feat = torch.as_tensor(fast, dtype=torch.float32, device=dev)  # (K*R*R, 6)
        self._featT = self._feat.view(self.num_objects, R * R, 6).transpose(1, 2).contiguous()
        radius = reach(self.sponge_size, params)
        self.windows = torch.tensor([safe_window(r, radius) for r in rasters], dtype=torch.long)
        self._retreat_windows = (torch.tensor(
            [safe_window(r, _retreat_ball(self.sponge_size)) for r in rasters],
            dtype=torch.long) if params.max_compression > 0 else None)
        self.has_blocks = R % BLOCK == 0
        if mode == "block" and not self.has_blocks:
            raise CppRLError(f"footprint mode 'block' needs a resolution that is a multiple of "
                             f"{BLOCK}, got {R}; use mode=auto or another uv.resolution")
        if self.has_blocks:
            self._init_blocks(pos, valid)

    @classmethod
    def from_config(cls, cfg, geometries: Sequence, params: FootprintParams | None = None,
                    **kwargs) -> FootprintContact:
        """The model that stands in for the simulation of record ``cfg.contact`` on
        ``geometries`` (objects with ``raster`` and ``uvmap``): for the position press its press
        depth, press limit (``max_compression``) and seated tool (``normal_radius``) on the
        calibrated :class:`FootprintParams` (or ``params``'s other fields); for the force press
        :data:`FORCE_PRESS_PARAMS` (or ``params``) as they are, with the seated tool;
        ``kwargs`` go to the constructor."""
        if cfg.contact.press == "force":
            # The force press's depth and back-off are the force balance's: fitted, not set.
            params = params if params is not None else FORCE_PRESS_PARAMS
        else:
            base = params if params is not None else FootprintParams()
            params = dataclasses.replace(base, press_depth=float(cfg.contact.press_depth),
                                         max_compression=float(cfg.contact.max_compression))
        kwargs.setdefault("normal_radius", float(cfg.contact.normal_radius))
        return cls([g.raster for g in geometries], [g.uvmap for g in geometries],
                   tuple(cfg.sponge.size), params, **kwargs)

    def _init_blocks(self, pos: np.ndarray, valid: np.ndarray) -> None:
        """Per 8 x 8 block (index ``bi * (R / 8) + bj`` within an object): the features in block
        order ``_featB`` (K*NB, 6, 64), the mean position of the valid pixels ``_bcentre``
        (K, 3, NB), their largest distance to it ``_bradius`` (K, NB) (m), ``_bvalid``
        (K, NB): the block holds a valid pixel, and ``_bplane`` (K, 5, NB) float64: the normal
        of the valid pixels' best plane (3), their largest distance to the centre within it and
        off it (m), which bound a block's extent along a tool axis tighter than its radius."""
        K, R, B = self.num_objects, self.resolution, BLOCK
        nb = R // B
        self.blocks_per_side = nb

        def blocked(a: np.ndarray) -> np.ndarray:  # (K*R*R, c) -> (K, NB, 64, c)
            c = a.shape[-1]
            return (a.reshape(K, nb, B, nb, B, c).transpose(0, 1, 3, 2, 4, 5)
                    .reshape(K, nb * nb, B * B, c))

        feat = blocked(self._feat.cpu().numpy())  # (K, NB, 64, 6)
        self._featB = torch.as_tensor(np.ascontiguousarray(feat.transpose(0, 1, 3, 2)),
                                      device=self.device).view(K * nb * nb, 6, B * B)
        p = blocked(pos.astype(np.float64))
        w = blocked(valid.reshape(-1, 1).astype(np.float64))  # (K, NB, 64, 1)
        count = w.sum(axis=2)  # (K, NB, 1)
        centre = (p * w).sum(axis=2) / np.maximum(count, 1)
        dist = np.linalg.norm(p - centre[:, :, None], axis=-1) * w[..., 0]
        self._bcentre = torch.as_tensor(centre.transpose(0, 2, 1).copy(), dtype=torch.float32,
                                        device=self.device)
        self._bradius = torch.as_tensor(dist.max(axis=2), dtype=torch.float32, device=self.device)
        self._bvalid = torch.as_tensor(count[..., 0] > 0, device=self.device)
        d = (p - centre[:, :, None]) * w  # (K, NB, 64, 3), zero at invalid pixels
        normal = np.linalg.eigh(np.einsum("knpi,knpj->knij", d, d))[1][..., 0]  # (K, NB, 3)
        off = np.abs(np.einsum("knpi,kni->knp", d, normal))
        within = np.sqrt(np.maximum(np.square(d).sum(-1) - off ** 2, 0.0))
        self._bplane = torch.as_tensor(
            np.concatenate([normal, within.max(axis=2)[..., None], off.max(axis=2)[..., None]],
                           axis=-1).transpose(0, 2, 1).copy(), device=self.device)

    # ------------------------------------------------------------------ input
    def _check(self, object_index, poses) -> tuple[torch.Tensor, torch.Tensor]:
        k = torch.as_tensor(object_index, device=self.device)
        p = torch.as_tensor(poses, device=self.device)
        if k.ndim != 1 or p.shape != (len(k), 3):
            raise CppRLError(f"object_index has shape {tuple(k.shape)} and poses "
                             f"{tuple(p.shape)}; pass (N,) indices and (N, 3) poses (u, v, "
                             f"heading)")
        if k.dtype.is_floating_point or k.dtype.is_complex or k.dtype == torch.bool:
            raise CppRLError(f"object_index has dtype {k.dtype}; pass integer (long) indices")
        if not (p.dtype.is_floating_point or p.dtype.is_complex):
            p = p.double()
        if len(k) and (int(k.min()) < 0 or int(k.max()) >= self.num_objects):
            raise CppRLError(f"object_index out of range: got {int(k.min())}..{int(k.max())} "
                             f"for {self.num_objects} objects; pass indices in 0.."
                             f"{self.num_objects - 1}")
        if p.is_complex() or not bool(torch.isfinite(p).all()):
            raise CppRLError("poses contain NaN or inf; pass finite real (u, v, heading) poses")
        return k.long(), p.to(torch.float64)

    # ------------------------------------------------------------------ pose frames
    def _frames(self, k: torch.Tensor, p: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Contact points S (N, 3) and tool frames T (N, 3, 3) (columns x, y, z), float64,
        sampled on the raster."""
        R = self.resolution
        if self.kernel and kernels.available(p):  # the same float64 arithmetic, one loop
            return kernels.tool_frames(p, k, R, self._pos64, self._nrm64, self._jac64,
                                       self._seat64)
        base = k * (R * R)
        uv = (p[:, :2].clamp(-1.0, 1.0) + 1.0) * (0.5 * R)  # pixel units, 0 at the edge
        cont = uv - 0.5  # pixel-centre coordinates
        lo = cont.floor().clamp(0, R - 2)
        f = (cont - lo).clamp(0.0, 1.0)
        c00 = base + lo[:, 1].long() * R + lo[:, 0].long()
        corners = torch.stack([c00, c00 + 1, c00 + R, c00 + R + 1], dim=1)  # (N, 4)
        fu, fv = f[:, 0:1], f[:, 1:2]
        w = torch.cat([(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv], dim=1)
        s = torch.einsum("nc,ncd->nd", w, self._pos64[corners])
        n = torch.einsum("nc,ncd->nd", w, self._nrm64[corners])
        n = n / n.norm(dim=1, keepdim=True)
        near = uv.floor().clamp(0, R - 1).long()
        J = self._jac64[base + near[:, 1] * R + near[:, 0]]  # (N, 3, 2)
        h = p[:, 2]
        t = torch.einsum("nij,nj->ni", J, torch.stack([h.cos(), h.sin()], dim=1))
        t = t - (t * n).sum(dim=1, keepdim=True) * n
        y = t / t.norm(dim=1, keepdim=True).clamp_min(1e-12)
        if self._seat64 is not None:  # the seated tool: y projected onto the seated plane
            m = torch.einsum("nc,ncd->nd", w, self._seat64[corners])
            m = m / m.norm(dim=1, keepdim=True).clamp_min(1e-12)
            ys = y - (y * m).sum(dim=1, keepdim=True) * m
            ok = ys.norm(dim=1, keepdim=True) > 1e-9
            n = torch.where(ok, m, n)
            y = torch.where(ok, ys / ys.norm(dim=1, keepdim=True).clamp_min(1e-300), y)
        z = -n
        x = torch.linalg.cross(y, z, dim=1)
        return s, torch.stack([x, y, z], dim=2)

    def tool_frames(self, object_index: torch.Tensor, poses: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The model's contact points S (N, 3) (m) and tool frames T (N, 3, 3) (columns
        x, y, z in world coordinates), float64."""
        return self._frames(*self._check(object_index, poses))

    @property
    def frame_terms(self) -> tuple:
        """What the frames kernels (:func:`cpp_rl.kernels.tool_frames`,
        :func:`cpp_rl.kernels.press.frame_one`) take after the poses and objects: the raster
        side R and, per pixel of every object (K R R rows, float64), its point (., 3), normal
        (., 3), Jacobian dS/d(u, v) (., 3, 2) and seated normal (., 3; None without a seated
        tool)."""
        return (self.resolution, self._pos64, self._nrm64, self._jac64, self._seat64)

    def _retreat(self, k: torch.Tensor, p: torch.Tensor, s: torch.Tensor, T: torch.Tensor
                 ) -> torch.Tensor | None:
        """The press limit's back-off (N,) at each pose (:func:`press_retreat`), from the
        pixels of a window around the pose that holds the sponge's rectangle; None when the
        limit is off (nothing added to the hot path)."""
        N, R = len(k), self.resolution
        if self._retreat_windows is None:
            return None
        if N == 0:
            return torch.zeros(0, dtype=s.dtype, device=s.device)
        if self.has_blocks:
            return self._retreat_blocks(k, s, T)
        W = int(self._retreat_windows[k.cpu()].max())
        centre = ((p[:, :2].clamp(-1.0, 1.0) + 1.0) * (0.5 * R)).floor().long().clamp(0, R - 1)
        start = (centre - W // 2).clamp(0, R - W)  # (N, 2): column, row
        ar = torch.arange(W, device=self.device)
        flat = ((start[:, 1, None, None] + ar[None, :, None]) * R + start[:, 0, None, None]
                + ar[None, None, :]).view(N, W * W) + (k * (R * R))[:, None]
        xyz = torch.bmm(self._pos64[flat] - s[:, None, :], T)  # (N, W*W, 3)
        q = torch.cat([xyz, torch.ones_like(xyz[..., :1])], dim=-1)
        return press_retreat(q, self._valid[flat], self.sponge_size, self.params)

    def _rise_kernel(self, k: torch.Tensor, s: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
        """The press limit's rise (N,) float64 per pose, by :func:`cpp_rl.kernels.press_rise`.
        Rises up to ``max_compression - press_depth`` give no back-off, so the search stops
        there (the back-off is the same)."""
        return kernels.press_rise(s, T, k, *self._rise_terms())

    def _rise_terms(self) -> tuple:
        """:func:`cpp_rl.kernels.press_rise`'s arguments after the poses: the blocks, the
        rectangle's half sides, the ball, the block planes and the floor."""
        floor = max(self.params.max_compression - self.params.press_depth, 0.0)
        return (self._bcentre, self._bradius, self._bvalid, self._featB,
                0.5 * self.sponge_size[0], 0.5 * self.sponge_size[1],
                _retreat_ball(self.sponge_size), self._bplane, floor)

    def _retreat_blocks(self, k: torch.Tensor, s: torch.Tensor, T: torch.Tensor
                        ) -> torch.Tensor:
        """:meth:`_retreat` on the 8 x 8 blocks within reach of each pose (float32 pixel
        coordinates): the blocks whose bounding sphere meets the ball of the rectangle's half
        diagonal around S and the rectangle's slab, then the highest pixel under the rectangle
        in that ball."""
        if self.kernel and kernels.available(s):  # the same search, fused (float64 pixels)
            return _back_off(self._rise_kernel(k, s, T).to(s.dtype), self.params)
        N, nb2, c = len(k), self.blocks_per_side ** 2, 512
        hx, hy = 0.5 * self.sponge_size[0], 0.5 * self.sponge_size[1]
        ball = _retreat_ball(self.sponge_size)
        s32, T32 = s.float(), T.float()
        centre = self._bcentre.expand(N, -1, -1) if self.num_objects == 1 else self._bcentre[k]
        radius = self._bradius[0] if self.num_objects == 1 else self._bradius[k]
        Tt = T32.transpose(1, 2).contiguous()  # rows: tool x, y, z in world coordinates
        off = torch.einsum("nd,ndc->nc", s32, T32).unsqueeze(2)  # (N, 3, 1)
        # a block can hold a pixel under the rectangle within the ball only if its bounding
        # sphere (centre c, radius r) meets both: |T^T (c - S)| and its x, y within reach
        qc = torch.baddbmm(off, Tt, centre, beta=-1)  # (N, 3, NB) block centres, tool frame
        slack = radius + 1e-4
        ok = ((qc.square().sum(1) <= (ball + slack).square()) & (qc[:, 0].abs() <= hx + slack)
              & (qc[:, 1].abs() <= hy + slack))
        ok &= self._bvalid[0] if self.num_objects == 1 else self._bvalid[k]
        env, block = torch.nonzero(ok, as_tuple=True)
        flat = block if self.num_objects == 1 else block + k[env] * nb2
        rise = torch.zeros(N, dtype=torch.float32, device=self.device)
        for i in range(0, len(env), c):
            e = env[i:i + c]
            pos = self._featB.index_select(0, flat[i:i + c])[:, :3]  # (c, 3, 64)
            xyz = torch.baddbmm(off.index_select(0, e), Tt.index_select(0, e), pos, beta=-1)
            inside = ((xyz[:, 0].abs() <= hx) & (xyz[:, 1].abs() <= hy)
                      & (xyz.square().sum(1) <= ball * ball))
            height = torch.where(inside, -xyz[:, 2], 0.0).amax(dim=1)  # (c,)
            rise.scatter_reduce_(0, e, height, reduce="amax")
        return _back_off(rise.to(s.dtype), self.params)

    def _operator_terms(self) -> tuple[tuple[float, float, float], float, float, float, float]:
        """The operators' constants: the scales of the tool x, y, z rows, the sag, the band's
        middle z and the normal test's middle and half width."""
        p = self.params
        z_half = 0.5 * (p.band_above + p.band_below)
        return ((1 / self.half[0], 1 / self.half[1], 1 / z_half), p.sag,
                p.press_depth + 0.5 * (p.band_below - p.band_above),
                0.5 * (1 + _COS_SLACK + p.min_cos), 0.5 * (1 + _COS_SLACK - p.min_cos))

    def _operators(self, s: torch.Tensor, T: torch.Tensor, retreat: torch.Tensor | None = None
                   ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per pose ``A`` (N, 4, 6) and ``b`` (N, 4, 1), float32: a pixel with features
        ``f = [S, n]`` is touched iff ``max |A f - b| <= 1``; ``retreat`` (N,) raises each
        pose's bottom plane (the press limit)."""
        (sx, sy, sz), sag, z_mid, c_mid, c_half = self._operator_terms()
        if self.kernel and kernels.available(T):
            return kernels.operators(s, T, retreat, (sx, sy, sz), sag, z_mid, c_mid, c_half)
        scale = torch.tensor([sx, sy, sz], dtype=T.dtype, device=T.device)
        p = self.params
        z_half = 0.5 * (p.band_above + p.band_below)  # divided by below, as this code always did
        N = len(s)
        A = torch.zeros(N, 4, 6, dtype=T.dtype, device=T.device)
        A[:, :3, :3] = T.transpose(1, 2) * scale[:, None]
        A[:, 3, 3:] = -T[:, :, 2] / c_half  # the surface normal n = -z
        b = torch.empty(N, 4, 1, dtype=T.dtype, device=T.device)
        b[:, :3, 0] = torch.einsum("nd,ndc->nc", s, T) * scale
        b[:, 0, 0] += p.sag * -T[:, 2, 0] / self.half[0]  # the sag along gravity (world -z)
        b[:, 2, 0] += z_mid / z_half
        if retreat is not None:
            b[:, 2, 0] -= retreat / z_half
        b[:, 3, 0] = c_mid / c_half
        return A.float(), b.float()

    # ------------------------------------------------------------------ evaluation
    def _curl_coeffs(self, retreat: torch.Tensor | None, n: int) -> torch.Tensor | None:
        """Per pose (n,) float32 the curl in normalised units, ``curl hx^2 / z_half`` (the curl
        depends on the press's back-off, :meth:`FootprintParams.curl_at`); None if 0."""
        if self.params.curl == 0 and self.params.free_curl == 0:
            return None
        curl = self.params.curl_at(0.0 if retreat is None else retreat.float())
        if not torch.is_tensor(curl):
            if curl == 0:
                return None
            curl = torch.full((n,), curl, dtype=torch.float32, device=self.device)
        return (curl * self._curl_scale).float()

    @staticmethod
    def _curl(q: torch.Tensor, ck: torch.Tensor | None) -> torch.Tensor:
        """Add the bottom's curl to the normalised z row of ``q`` (n, 4, m), in place: with
        ``q0 = x' / hx``, ``z' = z + curl x'^2`` becomes ``q2 += ck * q0^2``, ``ck`` (n,) the
        poses' :meth:`_curl_coeffs`."""
        if ck is not None:
            q[:, 2].addcmul_(q[:, 0], q[:, 0] * ck.unsqueeze(1))
        return q

    def _dense(self, k: torch.Tensor, A: torch.Tensor, b: torch.Tensor,
               ck: torch.Tensor | None) -> torch.Tensor:
        """Every pixel of each pose's object, one GEMM per object and chunk. (N, R*R) bool."""
        N, M, c = len(k), self.resolution ** 2, self.chunk
        out = torch.empty(N, M, dtype=torch.bool, device=self.device)
        objects = [0] if self.num_objects == 1 else torch.unique(k).tolist()
        for obj in objects:
            sel = None if self.num_objects == 1 else torch.nonzero(k == obj).squeeze(1)
            Ao, bo = (A, b) if sel is None else (A[sel], b[sel])
            co = ck if sel is None or ck is None else ck[sel]
            Ao, bo = Ao.reshape(-1, 6), bo.reshape(-1, 1)
            n = len(Ao) // 4
            res = out if sel is None else torch.empty(n, M, dtype=torch.bool, device=self.device)
            for i in range(0, n, c):
                q = torch.addmm(bo[4 * i:4 * (i + c)], Ao[4 * i:4 * (i + c)], self._featT[obj],
                                beta=-1).view(-1, 4, M)
                cc = None if co is None else co[i:i + c]
                torch.le(self._curl(q, cc).abs_().amax(dim=1), 1.0, out=res[i:i + c])
            if sel is not None:
                out[sel] = res
        return out

    def _window(self, k: torch.Tensor, p: torch.Tensor, A: torch.Tensor, b: torch.Tensor,
                W: int, ck: torch.Tensor | None) -> torch.Tensor:
        """Only a W x W pixel window around each pose. (N, R*R) bool."""
        N, R, c = len(k), self.resolution, self.chunk
        half = W // 2
        centre = ((p[:, :2].clamp(-1.0, 1.0) + 1.0) * (0.5 * R)).floor().long().clamp(0, R - 1)
        start = (centre - half).clamp(0, R - W)  # (N, 2): column, row
        ar = torch.arange(W, device=self.device)
        local = ((start[:, 1, None, None] + ar[None, :, None]) * R
                 + start[:, 0, None, None] + ar[None, None, :]).view(N, W * W)
        flat = local + (k * (R * R))[:, None]
        hit = torch.empty(N, W * W, dtype=torch.bool, device=self.device)
        for i in range(0, N, c):
            f = self._feat[flat[i:i + c]]  # (c, W*W, 6)
            q = torch.baddbmm(b[i:i + c], A[i:i + c], f.transpose(1, 2), beta=-1)
            cc = None if ck is None else ck[i:i + c]
            torch.le(self._curl(q, cc).abs_().amax(dim=1), 1.0, out=hit[i:i + c])
        out = torch.zeros(N, R * R, dtype=torch.bool, device=self.device)
        return out.scatter_(1, local, hit)

    def _candidates(self, k: torch.Tensor, A: torch.Tensor, b: torch.Tensor,
                    skip: torch.Tensor | None, ck: torch.Tensor | None) -> torch.Tensor:
        """(N, NB) bool: the blocks of each pose's object that may hold a touched pixel.

        With ``c`` a block's centre and ``r`` its radius, every valid pixel p of the block has
        ``|q_i(p) - q_i(c)| <= r * scale_i`` for the position rows (i = 0, 1, 2: the tool frame
        is orthonormal), so a block whose interval misses ``[-1, 1]`` on row 0, 1 or on the
        curled row 2 (``q_2 + k q_0^2``) holds no touched pixel."""
        centre = self._bcentre.expand(len(k), -1, -1) if self.num_objects == 1 else \
            self._bcentre[k]
        radius = self._bradius[0] if self.num_objects == 1 else self._bradius[k]  # (NB,)|(N,NB)
        q = torch.baddbmm(b[:, :3], A[:, :3, :3], centre, beta=-1)  # (N, 3, NB)
        scale = A[:, :3, :3].norm(dim=2, keepdim=True)  # (N, 3, 1): 1 / hx, 1 / hy, 1 / z_half
        d = radius.unsqueeze(-2) * scale  # (N, 3, NB)
        lim = 1.0 + _BLOCK_SLACK
        a0 = q[:, 0].abs()
        ok = (a0 - d[:, 0] <= lim) & (q[:, 1].abs() - d[:, 1] <= lim)
        if ck is not None:
            m0 = (a0 - d[:, 0]).clamp_min(0.0).square()  # smallest q_0^2 in the block
            big = (a0 + d[:, 0]).square()  # largest q_0^2
            up, down = ck.clamp_min(0.0).unsqueeze(1), ck.clamp_max(0.0).unsqueeze(1)
            lo = q[:, 2] - d[:, 2] + up * m0 + down * big
            hi = q[:, 2] + d[:, 2] + up * big + down * m0
        else:
            lo, hi = q[:, 2] - d[:, 2], q[:, 2] + d[:, 2]
        ok &= (lo <= lim) & (hi >= -lim)
        ok &= self._bvalid[0] if self.num_objects == 1 else self._bvalid[k]
        if skip is not None:
            ok &= ~skip
        return ok

    def _eval_blocks(self, k: torch.Tensor, A: torch.Tensor, b: torch.Tensor,
                     env: torch.Tensor, block: torch.Tensor, ck: torch.Tensor | None
                     ) -> torch.Tensor:
        """(P, 64) bool: the touched pixels of blocks ``block`` (P,) for poses ``env`` (P,),
        pixel ``8 * r + c`` of a block being its row r, column c."""
        P, B2, c = len(env), BLOCK * BLOCK, 512
        hit = torch.empty(P, B2, dtype=torch.bool, device=self.device)
        nb2 = self.blocks_per_side ** 2
        flat = block if self.num_objects == 1 else block + k[env] * nb2
        for i in range(0, P, c):  # chunks keep the (c, 4, 64) intermediates in cache
            e = env[i:i + c]
            f = self._featB.index_select(0, flat[i:i + c])  # (c, 6, 64)
            q = torch.baddbmm(b.index_select(0, e), A.index_select(0, e), f, beta=-1)
            cc = None if ck is None else ck.index_select(0, e)
            torch.le(self._curl(q, cc).abs_().amax(dim=1), 1.0, out=hit[i:i + c])
        return hit

    def _pose_operators(self, k: torch.Tensor, p: torch.Tensor
                        ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Each pose's frame, press-limit back-off, operators ``A``, ``b`` and curl ``ck``."""
        s, T = self._frames(k, p)
        if (self.kernel and kernels.available(s) and self.has_blocks and len(k)
                and self._retreat_windows is not None):
            # the same steps in two kernels: the press limit's rise, then the back-off, the
            # curl and the operators in one loop
            q = self.params
            retreat, A, b, ck = kernels.press_operators(
                s, T, self._rise_kernel(k, s, T), q.press_depth, q.max_compression, q.curl,
                q.free_curl, q.free_curl_span, self._curl_scale, *self._operator_terms())
            return A, b, ck
        retreat = self._retreat(k, p, s, T)
        A, b = self._operators(s, T, retreat)
        return A, b, self._curl_coeffs(retreat, len(k))

    def _kernel_blocks(self, k: torch.Tensor, A: torch.Tensor, b: torch.Tensor,
                       ck: torch.Tensor | None, skip: torch.Tensor | None
                       ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`_candidates` and :meth:`_eval_blocks` in the fused numba kernel."""
        return kernels.touched_blocks(A, b, ck, k, self._bcentre, self._bradius, self._bvalid,
                                      self._featB, skip, _BLOCK_SLACK)

    def touched_blocks(self, object_index: torch.Tensor, poses: torch.Tensor,
                       skip: torch.Tensor | None = None
                       ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The touched pixels as 8 x 8 blocks (the block evaluation of :meth:`touched`).

        Parameters
        ----------
        object_index : (N,) long
        poses : (N, 3) float
        skip : (N, NB) bool, optional
            Blocks not to evaluate (NB = (R / 8)^2, block ``bi * R / 8 + bj`` covers rows
            ``8 bi ..``, columns ``8 bj ..``); their pixels are left out of the result.

        Returns
        -------
        env : (P,) long
            The pose of each evaluated block, in increasing order.
        block : (P,) long
            The block's index within the raster.
        hit : (P, 64) bool
            Its touched pixels, row-major within the block. Blocks not returned hold no
            touched pixel (or were skipped).
        """
        if not self.has_blocks:
            raise CppRLError(f"touched_blocks needs a resolution that is a multiple of {BLOCK}, "
                             f"got {self.resolution}; use touched()")
        with _threads(self.threads), torch.no_grad():
            k, p = self._check(object_index, poses)
            if skip is not None:
                skip = torch.as_tensor(skip, device=self.device)
                if skip.shape != (len(k), self.blocks_per_side ** 2) or skip.dtype != torch.bool:
                    raise CppRLError(f"skip has shape {tuple(skip.shape)} and dtype {skip.dtype};"
                                     f" pass (N, {self.blocks_per_side ** 2}) bool, one row per "
                                     f"pose")
            A, b, ck = self._pose_operators(k, p)
            if self.kernel and kernels.available(A):
                return self._kernel_blocks(k, A, b, ck, skip)
            env, block = torch.nonzero(self._candidates(k, A, b, skip, ck), as_tuple=True)
            return env, block, self._eval_blocks(k, A, b, env, block, ck)

    def press_into(self, object_index: torch.Tensor, poses: torch.Tensor,
                   state: BlockState) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Press every pose straight into a coverage env's block state, or None where this
        model cannot (no numba kernels, or a raster that is not in blocks): the env then takes
        :meth:`touched_blocks` and updates its state itself.

        The fused kernel (:func:`cpp_rl.kernels.press_blocks`) runs, per env, what
        :meth:`touched_blocks` runs (frame, press limit, operators, blocks; finished blocks
        skipped) and the env's update (:func:`cpp_rl.kernels.update_blocks`), with the same
        results bit for bit. The poses are the env's own: (N, 3) finite, indices in range;
        they are not checked again here (:meth:`touched` checks them).

        Args:
            object_index: (N,) long; poses: (N, 3) float.
            state: the env's :class:`~cpp_rl.contact.BlockState` (coverage, valid, done,
                tv_blk, tv_e, tv_b, area_b), as :func:`cpp_rl.kernels.update_blocks` takes it.

        Returns:
            The new area (N,) and new pixel count (N,) float32, or None.
        """
        n = len(object_index)
        if not (self.kernel and self.has_blocks and n and kernels.available(poses)):
            return None
        q = self.params
        frames = self.frame_terms
        limited = self._retreat_windows is not None  # the press limit (_pose_operators)
        limit = (q.press_depth, q.max_compression, q.curl, q.free_curl, q.free_curl_span,
                 self._curl_scale) if limited else None
        curl = None if limited else self._curl_coeffs(None, n)
        return kernels.press_blocks(poses.to(torch.float64), object_index.long(), frames,
                                    self._rise_terms(), self._operator_terms(), limit, curl,
                                    _BLOCK_SLACK, *state)

    def _scatter_blocks(self, n: int, env: torch.Tensor, block: torch.Tensor,
                        hit: torch.Tensor) -> torch.Tensor:
        """(n, R*R) bool full rasters holding the blocks' pixels (zero elsewhere)."""
        R, nb = self.resolution, self.blocks_per_side
        out = torch.zeros(n, R, R // BLOCK, BLOCK, dtype=torch.bool, device=self.device)
        rows = (block // nb * BLOCK).unsqueeze(1) + torch.arange(BLOCK, device=self.device)
        out[env.unsqueeze(1), rows, (block % nb).unsqueeze(1)] = hit.view(-1, BLOCK, BLOCK)
        return out.view(n, R * R)

    def touched(self, object_index: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """Pixels touched by the sponge pressed at each pose.

        Parameters
        ----------
        object_index : (N,) long
        poses : (N, 3) float
            ``(u, v, heading)``, heading in radians (0 = +u); u, v are clamped to [-1, 1].

        Returns
        -------
        (N, R, R) bool
            Row = v, column = u; valid pixels only.
        """
        with _threads(self.threads), torch.no_grad():
            k, p = self._check(object_index, poses)
            N, R = len(k), self.resolution
            if N == 0:
                return torch.zeros(0, R, R, dtype=torch.bool, device=self.device)
            A, b, ck = self._pose_operators(k, p)
            if self.has_blocks and self.mode in ("auto", "block"):
                # the fused blocks (numba): faster than the torch paths here (throughput.py,
                # contact_steps_per_s), and they evaluate about the footprint's area only
                if self.kernel and kernels.available(A):
                    env, block, hit = self._kernel_blocks(k, A, b, ck, None)
                    return self._scatter_blocks(N, env, block, hit).view(N, R, R)
                env, block = torch.nonzero(self._candidates(k, A, b, None, ck), as_tuple=True)
                if self.mode == "block" or BLOCK_COST * len(env) * BLOCK ** 2 < N * R * R:
                    hit = self._eval_blocks(k, A, b, env, block, ck)
                    return self._scatter_blocks(N, env, block, hit).view(N, R, R)
            W = int(self.windows.max() if self.num_objects == 1 else self.windows[k.cpu()].max())
            use_window = (self.mode == "window"
                          or (self.mode == "auto" and WINDOW_COST * W * W < R * R))
            out = self._window(k, p, A, b, W, ck) if use_window else self._dense(k, A, b, ck)
            return out.view(N, R, R)

    # ------------------------------------------------------------------ reference, calibration
    def tool_coordinates(self, object_index: torch.Tensor, poses: torch.Tensor,
                         dtype: torch.dtype = torch.float64
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Every pixel in the tool frame of each pose (full raster; slow).

        Returns
        -------
        q : (N, R, R, 4) float
            Tool-frame x, y, z (m; z into the surface, origin at S) and the cosine between the
            pixel's normal and the surface normal at S.
        valid : (N, R, R) bool
        down_x : (N, 1, 1) float
            Gravity's direction (world -z) dotted with each pose's tool x.
        """
        k, p = self._check(object_index, poses)
        R, K = self.resolution, self.num_objects
        s, T = self._frames(k, p)
        pos = self._pos64.view(K, R * R, 3)[k].to(dtype)
        nrm = self._nrm64.view(K, R * R, 3)[k].to(dtype)
        T, s = T.to(dtype), s.to(dtype)
        xyz = torch.bmm(pos - s[:, None, :], T)
        cos = torch.bmm(nrm, -T[:, :, 2:])
        q = torch.cat([xyz, cos], dim=2)
        return q.view(-1, R, R, 4), self._valid.view(K, R, R)[k], -T[:, 2, 0].view(-1, 1, 1)

    def touched_reference(self, object_index: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """:meth:`touched` the plain way: float64, full raster, no window. (N, R, R) bool."""
        q, valid, down_x = self.tool_coordinates(object_index, poses)
        n = q.shape[0]
        retreat = press_retreat(q.view(n, -1, 4), valid.reshape(n, -1), self.sponge_size,
                                self.params)
        return footprint_mask(q, valid, self.half, self.params, down_x, retreat.view(-1, 1, 1))


def make_footprint(cfg, geometries: Sequence, object_index: Sequence[int],
                   device: str = "cpu") -> FootprintContact:
    """The backend of ``contact=footprint`` (the registry's factory): the model standing in
    for the simulation ``cfg.contact`` on ``geometries`` (:meth:`FootprintContact.from_config`);
    stateless, so ``object_index`` is not needed."""
    return FootprintContact.from_config(cfg, geometries, device=device)
