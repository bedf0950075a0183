"""Meshcat drawings of a palpation session: the stiffness map on the registered CAD
organ, the probed points, and the self-contained HTML recording.

Paths under ``/palpation`` in the Meshcat scene tree. The world drawing (the
robot, the tissue, the contact forces) comes from the station's
MeshcatVisualizer and ContactVisualizer.
"""

import numpy as np
import trimesh
from matplotlib import colormaps
from pydrake.common.value import Value
from pydrake.geometry import Rgba, Sphere
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem

from systems.estimation.pose import invert

# Where Meshcat listens: this machine only. Drake's own default is every
# interface ("*", though its log line says localhost): anyone on the
# network could then watch, and drive, the scene.
DEFAULT_MESHCAT_HOST = "127.0.0.1"

MAP_PATH = "/palpation/stiffness_map"
# The organ's own drawing (MeshcatVisualizer's path for the world-fixed
# visual "organ_visual"): hidden when the map is shown on the same surface.
ORGAN_VISUAL_PATH = "/drake/visualizer/organ_visual"
PROBES_PATH = "/palpation/probes"
# A hardware session's probe, where the robot's readings put it.
ROBOT_PROBE_PATH = "/palpation/robot_probe"
_GRAY = np.array([0.75, 0.72, 0.70])


def make_meshcat(host=DEFAULT_MESHCAT_HOST):
    """A Meshcat server listening on ``host`` only (default: loopback).

    Args:
        host: The interface to listen on: "127.0.0.1" (this machine),
            "*" (every interface) or an address of this machine.
    """
    from pydrake.geometry import Meshcat, MeshcatParams

    try:
        return Meshcat(MeshcatParams(host=host))
    except RuntimeError as err:
        raise ValueError(
            f"--meshcat-host {host}: Meshcat could not listen there ({err}): give an "
            "address of this machine (127.0.0.1, the default, or '*' for every interface)"
        ) from None


def stiffness_colours(values, vmin, vmax, cmap="viridis"):
    """(n, 3) RGB of stiffness values on a colormap, NaN gray."""
    values = np.asarray(values, dtype=float)
    t = np.clip((values - vmin) / max(vmax - vmin, 1e-12), 0.0, 1.0)
    rgb = colormaps[cmap](np.nan_to_num(t))[:, :3]
    rgb[~np.isfinite(values)] = _GRAY
    return rgb


def organ_map_mesh(mesh_C, X_CR, roi, predict, vmin, vmax, max_edge=1e-3):
    """The CAD organ placed in the robot frame by a registration, coloured by a map.

    Args:
        mesh_C: The organ surface in its CAD frame (trimesh, m).
        X_CR: 4x4 registration (robot frame R into C).
        roi: The RegionOfInterest (x-y, robot frame).
        predict: Callable (m, 2) x-y -> (m,) stiffness, N/m (the GP mean).
        vmin, vmax: The colour scale, N/m.
        max_edge: Edges are split to at most this length so the colours
            resolve the map, m.

    Returns:
        (V (n, 3) in R, F (m, 3), colours (n, 3)): upward-facing vertices
        over the ROI carry the map's colour, the rest is gray.
    """
    V, F = trimesh.remesh.subdivide_to_size(mesh_C.vertices, mesh_C.faces, max_edge)
    mesh_R = trimesh.Trimesh(V, F, process=False).apply_transform(invert(X_CR))
    V_R = np.asarray(mesh_R.vertices)
    up = mesh_R.vertex_normals[:, 2] > 0.2
    values = np.full(len(V_R), np.nan)
    on_map = up & roi.contains(V_R[:, :2])
    if on_map.any():
        values[on_map] = predict(V_R[on_map, :2])
    return V_R, np.asarray(F), stiffness_colours(values, vmin, vmax)


def draw_stiffness_map(meshcat, V, F, colours, path=MAP_PATH):
    """A per-vertex coloured triangle mesh in Meshcat."""
    meshcat.SetTriangleColorMesh(
        path,
        np.ascontiguousarray(V.T, dtype=float),
        np.ascontiguousarray(F.T, dtype=np.int32),
        np.ascontiguousarray(colours.T, dtype=float),
    )


def draw_probes(meshcat, points, values, vmin, vmax, radius=0.5e-3, path=PROBES_PATH):
    """Each probed contact point as a small sphere coloured by its stiffness."""
    meshcat.Delete(path)
    for k, (p, rgb) in enumerate(zip(points, stiffness_colours(values, vmin, vmax), strict=True)):
        meshcat.SetObject(f"{path}/{k}", Sphere(radius), Rgba(*rgb, 1.0))
        meshcat.SetTransform(f"{path}/{k}", RigidTransform(np.asarray(p, dtype=float)))


class RobotProbeView(LeafSystem):
    """Draws a hardware session's probe into the recording at the simulated
    time (the station has no plant to draw): the ball at the measured
    position, or at each probe's zero-force touch (``AddRobotProbeView``).

    Ports: position (3) or probe_record (abstract), as built.
    """

    def __init__(self, meshcat, radius, from_record=False, period=0.05):
        super().__init__()
        self._meshcat, self._radius = meshcat, radius
        self._position = self._record = None
        if from_record:
            self._record = self.DeclareAbstractInputPort("probe_record", Value(object()))
        else:
            self._position = self.DeclareVectorInputPort("position", 3)
        meshcat.SetObject(ROBOT_PROBE_PATH, Sphere(radius), Rgba(0.85, 0.55, 0.2, 1.0))
        self.DeclarePeriodicPublishEvent(period, 0.0, self.Draw)

    def Draw(self, context):
        if self._position is not None:
            p = np.asarray(self._position.Eval(context), dtype=float)
        else:
            rec = self._record.Eval(context)
            p = (
                np.full(3, np.nan)
                if rec is None
                else rec.contact_point + self._radius * rec.normal
            )
        if np.all(np.isfinite(p)):
            self._meshcat.SetTransform(
                ROBOT_PROBE_PATH, RigidTransform(p), time_in_recording=context.get_time()
            )
        return EventStatus.Succeeded()


def AddRobotProbeView(builder, meshcat, radius, position=None, record=None, period=0.05):
    """Add a ``RobotProbeView`` fed by the servo level's ``position`` output
    port or the probe level's ``probe_record`` one. Returns the system."""
    view = builder.AddNamedSystem(
        "robot_probe_view", RobotProbeView(meshcat, radius, position is None, period)
    )
    builder.Connect(position if position is not None else record, view.get_input_port(0))
    return view


def look_at_organ(meshcat, target, distance=0.17):
    """Point Meshcat's camera at ``target`` (the organ's centre, W) from
    ``distance`` away, above and in front (the organ is 0.1 m across; the
    default camera stands metres away)."""
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)
    target = np.asarray(target, dtype=float)
    direction = np.array([0.4, -0.55, 0.75])
    meshcat.SetCameraPose(target + distance * direction / np.linalg.norm(direction), target)


def finish_recording(
    meshcat, html_path, t_end, reveal=(MAP_PATH, PROBES_PATH), hide=(ORGAN_VISUAL_PATH,)
):
    """Stop the recording, show ``reveal`` from ``t_end`` on (hidden before)
    and ``hide`` until then, and write the self-contained HTML. The
    recording plays once on opening and stays on its last frame: the map on
    the registered organ.

    Returns:
        The HTML's size, bytes.
    """
    for path in reveal:
        meshcat.SetProperty(path, "visible", False, time_in_recording=0.0)
        meshcat.SetProperty(path, "visible", True, time_in_recording=t_end)
    for path in hide:
        if meshcat.HasPath(path):
            meshcat.SetProperty(path, "visible", True, time_in_recording=0.0)
            meshcat.SetProperty(path, "visible", False, time_in_recording=t_end)
    meshcat.StopRecording()
    recording = meshcat.get_mutable_recording()
    recording.set_loop_mode(type(recording).LoopMode.kLoopOnce)
    recording.set_clamp_when_finished(True)
    meshcat.PublishRecording()
    html = meshcat.StaticHtml()
    with open(html_path, "w") as f:
        f.write(html)
    return len(html.encode())


# How long one headless Chromium screenshot may take, s.
SCREENSHOT_TIMEOUT_S = 120

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


def find_chromium():
    """The Chromium binary: $PALPATION_CHROMIUM, else chromium on the path, else None."""
    import os
    import shutil

    return os.environ.get("PALPATION_CHROMIUM") or shutil.which("chromium")


# Injected by ``screenshot(at_end=True)``: pause the recording and jump to its end.
_SEEK_END = (
    "<script>window.addEventListener('load', () => setTimeout(() => {"
    " viewer.animator.pause(); viewer.animator.seek(viewer.animator.duration); }, 100));</script>"
)


def screenshot(html_path, png_path, wait_ms=8000, size=(1200, 900), chromium=None, at_end=False):
    """A headless Chromium screenshot of a recording, after ``wait_ms`` of the
    page's (virtual) time, or (``at_end``) of its last frame: the page is
    copied with a script that pauses the animation and seeks to its end.

    Raises:
        FileNotFoundError: no Chromium (install Debian's ``chromium``).
        RuntimeError: Chromium wrote no screenshot (with its output).
    """
    import os
    import subprocess
    import tempfile

    chromium = chromium or find_chromium()
    if not chromium:
        raise FileNotFoundError(
            "no chromium on the path: install Debian's chromium (apt-get install chromium) "
            "or set PALPATION_CHROMIUM to a Chromium binary"
        )
    png_path = os.path.abspath(png_path)
    if os.path.exists(png_path):
        os.remove(png_path)
    with tempfile.TemporaryDirectory() as profile:
        page = os.path.abspath(html_path)
        if at_end:
            with open(html_path) as f:
                html = f.read()
            page = os.path.join(profile, "at_end.html")
            with open(page, "w") as f:
                f.write(html.replace("</body>", _SEEK_END + "</body>", 1))
        command = [
            chromium,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={profile}",
            f"--window-size={size[0]},{size[1]}",
            f"--virtual-time-budget={int(wait_ms)}",
            f"--screenshot={png_path}",
            "file://" + page,
        ]
        # Headless Chromium now and then never exits (seen once in five runs
        # of the test suite, where it takes 10 to 30 s): try again once.
        for attempt in range(2):
            try:
                result = subprocess.run(
                    command, capture_output=True, text=True, timeout=SCREENSHOT_TIMEOUT_S
                )
                break
            except subprocess.TimeoutExpired:
                if attempt == 1:
                    raise RuntimeError(
                        f"chromium did not finish a screenshot of {html_path} within "
                        f"{SCREENSHOT_TIMEOUT_S} s, twice"
                    ) from None
    if not os.path.exists(png_path):
        raise RuntimeError(f"chromium wrote no screenshot: {result.stderr[-2000:]}")
    return png_path
