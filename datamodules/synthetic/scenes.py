"""Procedural static scenes rendered with exact depth, intrinsics and poses (NumPy, no GPU).

Letter legend: V views, H x W pixels. World frame: metres, z up. Cameras: OpenCV axes (x right,
y down, z forward), ``c2w`` camera-to-world, K in pixels, depth = z in the camera frame.

A scene is either a room (the inside of a box) or an outdoor ground plane under the sky, with a
few boxes and spheres. Surfaces are flat-coloured or carry a procedural texture whose period is
proportional to the scene size, so the images alone do not reveal the metric scale (depth and pose
priors do) and flat surfaces leave texture-less regions. Rays that hit nothing are sky: depth 0,
``sky`` True. Every scene and trajectory is a deterministic function of its seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcut3r.geometry import axis_angle_to_matrix_np

EPS = 1e-6


@dataclass
class SceneConfig:
    """How scenes and camera paths are drawn.

    Args:
        height, width: Image size in pixels.
        num_views: Views per clip.
        scale_range: Scene size in metres (room half-width, or outdoor object spread).
        outdoor_probability: Share of outdoor scenes (ground plane + sky).
        num_objects: Inclusive range of boxes/spheres per scene.
        fov_range: Horizontal field of view in degrees.
        flat_probability: Share of surfaces without texture.
        orbit_probability: Share of orbit trajectories (others walk through the scene).
        step_fraction: Camera displacement per view as a fraction of the scene size.
        pan_deg: Largest camera pan per view in degrees: each clip turns its cameras about the
            world's vertical axis by a rate drawn uniformly from [-pan_deg, pan_deg] per view,
            accumulated along the clip, on top of the path that keeps the scene centre in view
            (0 = no pan: the default scenes, unchanged).
    """

    height: int = 64
    width: int = 96
    num_views: int = 4
    scale_range: tuple[float, float] = (1.5, 6.0)
    outdoor_probability: float = 0.3
    num_objects: tuple[int, int] = (2, 5)
    fov_range: tuple[float, float] = (50.0, 75.0)
    flat_probability: float = 0.3
    orbit_probability: float = 0.4
    step_fraction: float = 0.08
    pan_deg: float = 0.0


@dataclass
class Clip:
    """One rendered clip.

    Attributes:
        images: (V, H, W, 3) uint8 RGB.
        depth: (V, H, W) float32 metres, 0 where invalid (sky).
        sky: (V, H, W) bool.
        intrinsics: (V, 3, 3) float32.
        c2w: (V, 4, 4) float32.
        scale: Scene size in metres.
        outdoor: Whether the scene is outdoor.
    """

    images: np.ndarray
    depth: np.ndarray
    sky: np.ndarray
    intrinsics: np.ndarray
    c2w: np.ndarray
    scale: float
    outdoor: bool


def _look_at(pos: np.ndarray, target: np.ndarray) -> np.ndarray:
    forward = target - pos
    forward = forward / np.linalg.norm(forward)
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-6:
        right = np.array([1.0, 0.0, 0.0])
    right = right / np.linalg.norm(right)
    down = np.cross(forward, right)
    c2w = np.eye(4)
    c2w[:3, :3] = np.stack([right, down, forward], axis=1)
    c2w[:3, 3] = pos
    return c2w


class _Scene:
    """Primitives with colours and textures; ``trace`` returns hit distance, normal and colour."""

    def __init__(self, rng: np.random.Generator, cfg: SceneConfig) -> None:
        self.scale = float(rng.uniform(*cfg.scale_range))
        self.outdoor = bool(rng.random() < cfg.outdoor_probability)
        s = self.scale
        self.room = None if self.outdoor else np.array([s, s * rng.uniform(0.7, 1.3), s * rng.uniform(0.6, 0.9)])
        self.surfaces: list[tuple[np.ndarray, float, bool, np.ndarray]] = []  # colour, period, flat, phase
        n_obj = int(rng.integers(cfg.num_objects[0], cfg.num_objects[1] + 1))
        self.boxes, self.spheres = [], []
        extent = 0.6 * s
        for _ in range(n_obj):
            centre = np.array([rng.uniform(-extent, extent), rng.uniform(-extent, extent), 0.0])
            size = s * rng.uniform(0.1, 0.35, size=3)
            if rng.random() < 0.5:  # a box standing on the floor
                self.boxes.append((centre - size * np.array([1, 1, 0]), centre + size * np.array([1, 1, 2])))
            else:
                r = float(size[0])
                self.spheres.append((centre + np.array([0, 0, r * rng.uniform(0.8, 2.0)]), r))
        count = (6 if self.room is not None else 1) + len(self.boxes) + len(self.spheres)
        for _ in range(count):
            colour = rng.uniform(0.15, 0.95, size=3)
            period = s * rng.uniform(0.05, 0.3)
            self.surfaces.append((colour, period, bool(rng.random() < cfg.flat_probability), rng.uniform(0, 6.3, 3)))
        self.light = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])

    def trace(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rays from origin o (3,) along unit d (N, 3): distance t (N,) (inf = sky), normal (N, 3),
        surface index (N,)."""
        n = d.shape[0]
        t_best = np.full(n, np.inf)
        normal = np.zeros((n, 3))
        surf = np.full(n, -1)
        k = 0
        if self.room is not None:  # inside of the box [-a, a] x [-b, b] x [0, c]
            lo = np.array([-self.room[0], -self.room[1], 0.0])
            hi = np.array([self.room[0], self.room[1], self.room[2]])
            with np.errstate(divide="ignore", invalid="ignore"):
                t_hi = (hi - o) / d
                t_lo = (lo - o) / d
            t_exit = np.where(d > 0, t_hi, np.where(d < 0, t_lo, np.inf))
            axis = np.argmin(t_exit, axis=1)
            t = t_exit[np.arange(n), axis]
            face = axis * 2 + (d[np.arange(n), axis] > 0)
            nrm = np.zeros((n, 3))
            nrm[np.arange(n), axis] = -np.sign(d[np.arange(n), axis])
            upd = t < t_best
            t_best[upd], normal[upd], surf[upd] = t[upd], nrm[upd], face[upd]
            k = 6
        else:  # ground disk z = 0 of radius 8 x scale (beyond it: sky)
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(d[:, 2] < -EPS, -o[2] / d[:, 2], np.inf)
            far = np.linalg.norm((o + np.where(np.isfinite(t), t, 0)[:, None] * d)[:, :2], axis=1) > 8 * self.scale
            t = np.where(far, np.inf, t)
            upd = (t > EPS) & (t < t_best)
            t_best[upd], normal[upd], surf[upd] = t[upd], np.array([0.0, 0.0, 1.0]), 0
            k = 1
        for lo, hi in self.boxes:
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = (lo - o) / d, (hi - o) / d
            t_near = np.nanmax(np.minimum(t1, t2), axis=1)
            t_far = np.nanmin(np.maximum(t1, t2), axis=1)
            hit = (t_near <= t_far) & (t_near > EPS) & (t_near < t_best)
            if hit.any():
                axis = np.argmax(np.minimum(t1, t2), axis=1)
                nrm = np.zeros((n, 3))
                nrm[np.arange(n), axis] = -np.sign(d[np.arange(n), axis])
                t_best[hit], normal[hit], surf[hit] = t_near[hit], nrm[hit], k
            k += 1
        for centre, r in self.spheres:
            oc = o - centre
            b = d @ oc
            disc = b * b - (oc @ oc - r * r)
            with np.errstate(invalid="ignore"):
                t = -b - np.sqrt(disc)
            hit = (disc > 0) & (t > EPS) & (t < t_best)
            if hit.any():
                p = o + t[hit, None] * d[hit]
                t_best[hit], normal[hit], surf[hit] = t[hit], (p - centre) / r, k
            k += 1
        return t_best, normal, surf

    def shade(self, points: np.ndarray, normal: np.ndarray, surf: np.ndarray) -> np.ndarray:
        """Colour (N, 3) in [0, 1] of hit points; sky pixels get a vertical gradient."""
        out = np.zeros((points.shape[0], 3))
        for idx, (colour, period, flat, phase) in enumerate(self.surfaces):
            m = surf == idx
            if not m.any():
                continue
            p = points[m] / period
            if flat:
                tex = np.ones(m.sum())
            else:
                checker = (np.floor(p[:, 0]) + np.floor(p[:, 1]) + np.floor(p[:, 2])) % 2
                wave = (
                    np.sin(2.1 * p[:, 0] + phase[0])
                    * np.sin(1.7 * p[:, 1] + phase[1])
                    * np.sin(1.3 * p[:, 2] + phase[2])
                )
                tex = 0.65 + 0.25 * checker + 0.1 * wave
            light = 0.45 + 0.55 * np.clip(normal[m] @ self.light, 0, 1)
            out[m] = np.clip(colour[None] * (tex * light)[:, None], 0, 1)
        return out


def _trajectory(rng: np.random.Generator, scene: _Scene, cfg: SceneConfig) -> list[np.ndarray]:
    s = scene.scale
    target = np.array([rng.uniform(-0.2, 0.2) * s, rng.uniform(-0.2, 0.2) * s, 0.35 * s])
    height = 0.4 * s if scene.room is None else scene.room[2] * rng.uniform(0.35, 0.6)
    if rng.random() < cfg.orbit_probability:  # orbit around the centre, looking at it
        radius = s * rng.uniform(0.6, 0.85) if scene.room is not None else s * rng.uniform(1.2, 2.0)
        angle0 = rng.uniform(0, 2 * math.pi)
        step = cfg.step_fraction * s / radius * rng.choice([-1, 1])
        pos = [
            np.array([radius * math.cos(angle0 + i * step), radius * math.sin(angle0 + i * step), height])
            for i in range(cfg.num_views)
        ]
        return [_look_at(p, target) for p in pos]
    # walk: start near a wall (or far out), move towards / across the scene, look ahead at a drifting target
    start_angle = rng.uniform(0, 2 * math.pi)
    start_r = s * (0.7 if scene.room is not None else 1.6)
    start = np.array([start_r * math.cos(start_angle), start_r * math.sin(start_angle), height])
    heading = (target - start) / np.linalg.norm(target - start)
    heading[2] = 0
    heading = heading / np.linalg.norm(heading)
    side = np.cross(heading, [0.0, 0.0, 1.0])
    drift = rng.uniform(-0.5, 0.5)
    poses = []
    for i in range(cfg.num_views):
        p = start + i * cfg.step_fraction * s * (heading + drift * side)
        look = target + i * 0.05 * s * side * rng.uniform(-1, 1)
        poses.append(_look_at(p, look))
    return poses


def _pan(poses: list[np.ndarray], seed: int, max_deg: float) -> list[np.ndarray]:
    """Turn camera i of ``poses`` (c2w (4, 4)) by i * rate about the world z axis through its
    centre; the rate is drawn from its own stream, so the scenes' other draws do not change."""
    if max_deg <= 0:
        return poses
    rate = math.radians(np.random.default_rng([seed, 1]).uniform(-max_deg, max_deg))
    out = []
    for i, c2w in enumerate(poses):
        turned = c2w.copy()
        turned[:3, :3] = axis_angle_to_matrix_np(np.array([0.0, 0.0, 1.0]), i * rate) @ c2w[:3, :3]
        out.append(turned)
    return out


def render_clip(seed: int, cfg: SceneConfig | None = None) -> Clip:
    """Draw and render one clip; the same seed gives the same clip."""
    cfg = cfg or SceneConfig()
    rng = np.random.default_rng(seed)
    scene = _Scene(rng, cfg)
    h, w = cfg.height, cfg.width
    fov = math.radians(rng.uniform(*cfg.fov_range))
    f = (w / 2) / math.tan(fov / 2)
    K = np.array([[f, 0, (w - 1) / 2 + rng.uniform(-1, 1)], [0, f, (h - 1) / 2 + rng.uniform(-1, 1)], [0, 0, 1]])
    v, u = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    pix = np.stack([u, v, np.ones_like(u)], axis=-1).reshape(-1, 3).astype(np.float64)
    rays_cam = pix @ np.linalg.inv(K).T  # z = 1
    images, depths, skies, c2ws = [], [], [], []
    for c2w in _pan(_trajectory(rng, scene, cfg), seed, cfg.pan_deg):
        d = rays_cam @ c2w[:3, :3].T
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        t, normal, surf = scene.trace(c2w[:3, 3], d / norm)
        sky = ~np.isfinite(t)
        t_safe = np.where(sky, 0.0, t)
        points = c2w[:3, 3] + (d / norm) * t_safe[:, None]
        colour = scene.shade(points, normal, surf)
        grad = np.clip(0.55 + 0.35 * (v.reshape(-1) / h), 0, 1)
        colour[sky] = np.stack([0.55 * grad, 0.7 * grad, 0.95 * np.ones_like(grad)], axis=1)[sky]
        depth = np.where(sky, 0.0, t_safe / norm[:, 0])  # distance along the ray -> camera z
        images.append((colour.reshape(h, w, 3) * 255 + 0.5).astype(np.uint8))
        depths.append(depth.reshape(h, w).astype(np.float32))
        skies.append(sky.reshape(h, w))
        c2ws.append(c2w.astype(np.float32))
    return Clip(
        images=np.stack(images),
        depth=np.stack(depths),
        sky=np.stack(skies),
        intrinsics=np.repeat(K[None].astype(np.float32), cfg.num_views, axis=0),
        c2w=np.stack(c2ws),
        scale=scene.scale,
        outdoor=scene.outdoor,
    )
