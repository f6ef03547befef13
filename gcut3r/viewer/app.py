"""The viewer's controls and server (``gcut3r view``), and its static HTML export.

Frames: world = the reconstruction's output frame (OpenCV axes: the scene's up is the first
camera's -y). Every control change recomputes the nodes of :class:`~gcut3r.viewer.layers.SceneLayers`
and sends what changed.
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gcut3r.io.scene_folder import POINT_SOURCES, SceneFolder
from gcut3r.viewer.access import start_guarded_server
from gcut3r.viewer.layers import SceneLayers, ViewSettings
from gcut3r.viewer.nodes import SceneGraph
from gcut3r.viewer.viser_backend import ViserBackend, require_viser


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def start_server(host: str, port: int) -> Any:
    """A ``viser.ViserServer`` on ``host:port`` (quiet; the next free port when taken) that talks
    only to its own page holding this run's token (:mod:`gcut3r.viewer.access`; open
    :func:`~gcut3r.viewer.access.viewer_url`)."""
    return start_guarded_server(require_viser(), host, port)


def initial_camera(c2w: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(position, look_at, up) of a view from behind, above and right of the first camera c2w
    (4, 4) towards ``scale`` metres ahead of it (OpenCV: right +x, down +y, forward +z)."""
    centre, right, up, forward = c2w[:3, 3], c2w[:3, 0], -c2w[:3, 1], c2w[:3, 2]
    position = centre + scale * (-0.7 * forward + 0.45 * up + 0.35 * right)
    return position, centre + scale * forward, up


def set_initial_camera(server: Any, c2w: np.ndarray, scale: float) -> None:
    position, look_at, up = initial_camera(c2w, scale)
    server.scene.set_up_direction(tuple(float(x) for x in up))
    server.initial_camera.position = tuple(float(x) for x in position)
    server.initial_camera.look_at = tuple(float(x) for x in look_at)
    server.initial_camera.up = tuple(float(x) for x in up)


class ViewerApp:
    """The controls of ``gcut3r view`` on a viser server, over one or more scenes.

    Args:
        server: A ``viser.ViserServer``.
        scenes: {label: folder} (e.g. :func:`gcut3r.io.scene_folder.find_scenes`); several for
            the demo (no priors / all priors / ground truth).
        settings: The initial settings.
        load_points: Points each scene keeps in memory (sets its pixel step).
    """

    def __init__(
        self,
        server: Any,
        scenes: Mapping[str, SceneFolder],
        settings: ViewSettings | None = None,
        load_points: int = 4_000_000,
    ) -> None:
        self.server = server
        self.layers = {label: SceneLayers(folder, load_points) for label, folder in scenes.items()}
        self.label = next(iter(self.layers))
        self.settings = settings or ViewSettings()
        #: the point size is this factor times the given --point-size, or each scene's own default
        self.size_factor = 1.0
        self.graph = SceneGraph(ViserBackend(server))
        # viser runs each control's callback on a worker thread: one lock around every
        # read-modify-write of the settings and the refresh that follows it
        self._lock = threading.Lock()
        first = self.layers[self.label]
        set_initial_camera(server, first.folder.c2w()[0], first.scale())
        self._frames: Any = None
        self._controls()
        with self._lock:
            self._refresh()

    @property
    def current(self) -> SceneLayers:
        return self.layers[self.label]

    def _controls(self) -> None:
        gui = self.server.gui
        self._info = gui.add_markdown("")
        if len(self.layers) > 1:
            scene = gui.add_dropdown("scene", tuple(self.layers), initial_value=self.label)
            scene.on_update(lambda _: self._set_scene(scene.value))
        source = gui.add_dropdown("points from", POINT_SOURCES, initial_value=self.settings.points_from)
        source.on_update(lambda _: self._set(points_from=source.value))
        top = max(20.0, float(self.settings.conf_threshold))
        conf = gui.add_slider("confidence >", 0.0, top, 0.1, float(self.settings.conf_threshold))
        conf.on_update(lambda _: self._set(conf_threshold=float(conf.value)))
        pct = gui.add_slider(
            "hide least confident %", 0.0, max(95.0, self.settings.conf_percentile), 1.0, self.settings.conf_percentile
        )
        pct.on_update(lambda _: self._set(conf_percentile=float(pct.value)))
        ps = gui.add_slider("point size ×", 0.1, 5.0, 0.1, 1.0)
        ps.on_update(lambda _: self._set_size(float(ps.value)))
        if max(len(lay) for lay in self.layers.values()) > 1:
            n = max(len(self.current), 2)
            r = self.current.frame_range(self.settings)
            self._frames = gui.add_multi_slider("frames", 0, n - 1, 1, (r.start, max(r.stop - 1, r.start)), min_range=0)
            self._frames.on_update(lambda _: self._set(frames=(int(self._frames.value[0]), int(self._frames.value[1]))))
        cams = gui.add_checkbox("cameras", self.settings.frusta)
        cams.on_update(lambda _: self._set(frusta=bool(cams.value)))
        traj = gui.add_checkbox("predicted trajectory", self.settings.trajectory)
        traj.on_update(lambda _: self._set(trajectory=bool(traj.value)))
        if any(lay.has_prior_poses for lay in self.layers.values()):
            prior = gui.add_checkbox("prior trajectory", self.settings.prior_trajectory)
            prior.on_update(lambda _: self._set(prior_trajectory=bool(prior.value)))

    def _set_scene(self, label: str) -> None:
        with self._lock:
            self.label = label
            self.settings = replace(self.settings, frames=None)  # every frame of the new scene
            if self._frames is not None:
                last = max(len(self.current), 2) - 1
                self._frames.max = last
                self._frames.value = (0, len(self.current) - 1)
            self._refresh()

    def _set_size(self, factor: float) -> None:
        with self._lock:
            self.size_factor = factor
            self._refresh()

    def _set(self, **changes: Any) -> None:
        with self._lock:
            self.settings = replace(self.settings, **changes)
            self._refresh()

    def shown_settings(self) -> ViewSettings:
        """The settings with the point size in metres for the current scene."""
        base = self.settings.point_size or self.current.default_point_size()
        return replace(self.settings, point_size=base * self.size_factor)

    def _refresh(self) -> None:
        """Recompute the nodes for the current scene and settings and send what changed (the
        caller holds the lock)."""
        settings = self.shown_settings()
        nodes = self.current.nodes(settings)
        self.graph.update(nodes)
        shown = len(nodes["/points"].xyz)  # type: ignore[union-attr]
        f = self.current.frame_range(settings)
        self._info.content = (
            f"**{markdown_text(self.label)}** — {len(self.current)} frames ({f.start}–{f.stop - 1} shown), "
            f"{shown:,} points, point size {settings.point_size:.3g} m  \n"
            f"{markdown_text(str(self.current.folder.meta.get('world_frame', '')))} frame, OpenCV axes, metres"
        )


def markdown_text(text: str) -> str:
    """``text`` (a scene label: a folder name, anything but ``/``) as literal text inside the info
    panel's Markdown: HTML and Markdown characters escaped, control characters dropped."""
    text = "".join(c for c in text if c.isprintable())
    text = text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return "".join("\\" + c if c in "\\`*_{}[]()#+-.!|~" else c for c in text)


def serve(
    scenes: Mapping[str, SceneFolder],
    settings: ViewSettings | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    server: Any = None,
) -> tuple[Any, ViewerApp]:
    """Start (or reuse) a viser server showing ``scenes``; returns (server, app). The server runs
    in background threads until ``server.stop()``."""
    own = server is None
    server = start_server(host, port) if own else server
    try:
        return server, ViewerApp(server, scenes, settings)
    except BaseException:
        if own:
            server.stop()
        raise


def export_html(folder: SceneFolder, path: Path, settings: ViewSettings | None = None) -> int:
    """Write one scene, as ``settings`` shows it, into a standalone HTML file (viser's embedded
    player: the page holds the scene, opens offline from disk, orbit and zoom work; no controls).
    Returns the file's size in bytes."""
    server = start_server("127.0.0.1", free_port())
    try:
        layers = SceneLayers(folder)
        set_initial_camera(server, folder.c2w()[0], layers.scale())
        graph = SceneGraph(ViserBackend(server))
        graph.update(layers.nodes(settings or ViewSettings()))
        html = server.get_scene_serializer().as_html()
    finally:
        server.stop()
    path.write_text(html)
    return path.stat().st_size
