"""meshcat scenes of a playback: the robot (any :class:`robots.arm.Arm`), demonstrations, reproductions and the goal frame.

A :class:`PlaybackScene` records meshcat commands (``set_object``, ``set_transform``,
``set_property``, ``set_animation``) instead of sending them to a server. From the record it

- writes one standalone HTML file (:meth:`PlaybackScene.save_html`) that holds meshcat's
  viewer script and every command, and plays the animation in any browser without a server;
- or replays the commands to a live viewer (:meth:`PlaybackScene.send`, or :meth:`PlaybackScene.flush`
  while a simulation runs: :mod:`robots.live_view`), for example one started by
  :func:`live_visualizer`, bound to 127.0.0.1.

Besides the robot it holds task props (:mod:`robots.scene_props`), lines, the goal frame, the
page text (title, runs, legend: :meth:`PlaybackScene.set_text`, :mod:`robots.scene_page`) and
a camera framed on the task (:meth:`PlaybackScene.frame`).

File size: meshcat's own ``static_html()`` of Baxter's DAE meshes is 42 MB
(docs/design.md#the-baxter-control-tick): the meshes hold about 410 000 triangles, sent once
per geometry (both arms repeat the same files). Here each mesh file is loaded once through
Pinocchio, simplified with fast-simplification (quadric decimation, part by part:
:mod:`robots.mesh_decimation`) to about ``max_faces`` triangles, and sent as binary
float32/uint32 buffers with vertex normals: a whole playback file is a few MB.
The other arms' meshes (Panda, UR5, from the same package) go the same way; links whose URDF
gives no material (Pinocchio's default grey) take the arm description's ``color``.
"""

from __future__ import annotations

import base64
import contextlib
import functools
import io
import os
import select
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.animation import Animation

from cdsp.exceptions import ParameterError
from cdsp.io import replacing
from cdsp.spaces import quaternion as quat
from robots.arm import Arm
from robots.mesh_decimation import decimate
from robots.playback import PlaybackReport
from robots.scene_page import OVERLAY_PATH, SECTIONS, standalone_page
from robots.scene_props import Prop

#: Colours (0xRRGGBB) used by the demos.
COLORS = {"demonstration": 0x808080, "reproduction": 0x1F77B4, "push": 0xFF7F0E, "goal_change": 0x2CA02C}

_VIEWER_JS = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
#: Pinocchio's colour of a geometry whose URDF gives no material.
_NO_MATERIAL = (0.9, 0.9, 0.9, 1.0)


@functools.lru_cache(maxsize=None)
def _visual_model(urdf: Path, package_dir: Path) -> pin.GeometryModel:
    model = pin.buildModelFromUrdf(str(urdf))
    return pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL, package_dirs=[str(package_dir)])


def visual_model(arm: Arm) -> pin.GeometryModel:
    """The visual geometries of the arm's whole robot (its URDF's meshes, loaded once per URDF)."""
    key = (arm.urdf, arm.package_dir)
    if key not in _LOADED:
        _LOADED.append(key)
    return _visual_model(*key)


_LOADED: list[tuple[Path, Path]] = []


def _loaded_visual_models() -> list[pin.GeometryModel]:
    """The visual models loaded so far (the cache of :func:`_visual_model`)."""
    return [_visual_model(*key) for key in _LOADED]


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    corners = vertices[faces]
    face_normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, faces[:, k], face_normals)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(length > 0, normals / np.where(length > 0, length, 1.0), [0.0, 0.0, 1.0])  # faces that cancel out
    return normals.astype(np.float32)


@functools.lru_cache(maxsize=None)
def simplified_mesh(mesh_path: str, max_faces: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One of a robot's visual meshes, decimated part by part to about ``max_faces`` triangles.

    Args:
        mesh_path: the ``meshPath`` of a geometry of a visual model already loaded
            (:func:`visual_model`).
        max_faces: the triangle budget.

    Returns:
        ``(vertices (n, 3) float32 [m], faces (m, 3) uint32, normals (n, 3) float32)``.
    """
    loaded = (g for model in _loaded_visual_models() for g in model.geometryObjects)
    geometry = next((g.geometry for g in loaded if g.meshPath == mesh_path), None)
    if geometry is None:
        raise ParameterError(f"no loaded visual model has the mesh {mesh_path}")
    vertices = np.asarray(geometry.vertices(), dtype=np.float64)
    triangles = (geometry.tri_indices(i) for i in range(geometry.num_tris))
    faces = np.array([[t[0], t[1], t[2]] for t in triangles], dtype=np.int64)
    # Part by part: one decimation of the whole mesh leaves fragments (robots/mesh_decimation.py).
    vertices, faces = decimate(vertices, faces, max_faces)
    # Decimation leaves degenerate faces and vertices no face uses (no normal): drop them.
    vertices, faces = np.asarray(vertices, dtype=np.float64), np.asarray(faces)
    corners = vertices[faces]
    area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    faces = faces[area > 1e-12]
    used, faces = np.unique(faces, return_inverse=True)
    vertices = np.asarray(vertices, dtype=np.float32)[used]
    faces = faces.reshape(-1, 3).astype(np.uint32)
    return vertices, faces, _vertex_normals(vertices, faces)


class _MeshGeometry(mg.Geometry):
    """A triangle mesh with vertex normals (meshcat's TriangularMeshGeometry has none: flat black)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray) -> None:
        super().__init__()
        self.vertices, self.faces, self.normals = vertices, faces, normals

    def lower(self, object_data: Any) -> dict[str, Any]:
        return {
            "uuid": self.uuid,
            "type": "BufferGeometry",
            "data": {
                "attributes": {
                    "position": mg.pack_numpy_array(self.vertices.T),
                    "normal": mg.pack_numpy_array(self.normals.T),
                },
                "index": mg.pack_numpy_array(self.faces.T),
            },
        }


class _Lowered:
    """A command already lowered to meshcat's message dict (what ``ViewerWindow.send`` takes)."""

    def __init__(self, data: dict[str, Any]) -> None:
        self._data = data

    def lower(self) -> dict[str, Any]:
        return self._data


def _color(rgba: np.ndarray) -> tuple[int, float]:
    r, g, b, a = (float(c) for c in rgba)
    return (int(r * 255) << 16) | (int(g * 255) << 8) | int(b * 255), a


def _matrix(placement: pin.SE3) -> np.ndarray:
    return np.asarray(placement.homogeneous, dtype=np.float64)


_Y_UP_TO_Z_UP = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])  # meshcat cylinders lie along y


class PlaybackScene:
    """A recorded meshcat scene of a robot and its playbacks.

    Args:
        arm: the arm whose playbacks are shown (the rest of the robot, Baxter's other arm say,
            stays in its locked posture).
        max_faces: triangle budget per mesh (the file size scales with it).
        fps: animation frame rate [1/s].
    """

    def __init__(self, arm: Arm, *, max_faces: int = 4000, fps: int = 25) -> None:
        if max_faces < 100 or fps < 1:
            raise ParameterError(f"max_faces must be >= 100 and fps >= 1, got {max_faces}, {fps}")
        self._arm = arm
        self._max_faces = int(max_faces)
        self._fps = int(fps)
        self._commands: list[dict[str, Any]] = []
        self._geometry = visual_model(arm)
        self._robot = arm.robot
        self._full = arm.full_model
        self._full_data = self._full.createData()
        self._geometry_data = pin.GeometryData(self._geometry)
        self._shown = [i for i, g in enumerate(self._geometry.geometryObjects) if not g.name.startswith("collision_")]
        self._animation_frames = 0
        self._carried: list[Prop] = []
        # Only geometries that move with the arm are animated (a smaller file).
        still, moved = self._placements(arm.neutral), self._placements(arm.neutral + 0.1 * (arm.limits.upper - arm.neutral))
        self._moving = [i for i, a, b in zip(self._shown, still, moved, strict=True) if not np.allclose(a, b)]
        self._add_robot()
        self._set_camera()

    # --- commands --------------------------------------------------------------------------
    def _record(self, command: Any) -> None:
        self._commands.append(command.lower())

    def _path(self, *parts: str) -> meshcat.path.Path:
        return meshcat.path.Path(("meshcat",) + tuple(p for part in parts for p in part.split("/") if p))

    def set_object(self, path: str, obj: Any) -> None:
        """Record a ``set_object`` of a meshcat object (Mesh, Line, ...) at ``path``."""
        self._record(meshcat.commands.SetObject(obj, path=self._path(path)))

    def set_transform(self, path: str, matrix: np.ndarray) -> None:
        """Record a ``set_transform`` (4x4) at ``path``."""
        self._record(meshcat.commands.SetTransform(np.asarray(matrix, dtype=np.float64), self._path(path)))

    def set_property(self, path: str, key: str, value: Any) -> None:
        """Record a ``set_property`` at ``path`` (an absolute meshcat path when it starts with /)."""
        path_obj = meshcat.path.Path(tuple(p for p in path.split("/") if p)) if path.startswith("/") else self._path(path)
        self._record(meshcat.commands.SetProperty(key, value, path_obj))

    @property
    def n_commands(self) -> int:
        """Number of recorded commands."""
        return len(self._commands)

    # --- content ---------------------------------------------------------------------------
    def _add_robot(self) -> None:
        for i in self._shown:
            g = self._geometry.geometryObjects[i]
            rgba = g.meshColor
            if self._arm.description.color is not None and np.allclose(rgba, _NO_MATERIAL):
                rgba = [*(((self._arm.description.color >> k) & 0xFF) / 255.0 for k in (16, 8, 0)), 1.0]
            color, opacity = _color(rgba)
            material = mg.MeshPhongMaterial(color=color, opacity=opacity, transparent=opacity < 1.0)
            geometry, local = self._primitive(g)
            self.set_object(f"{self._robot}/{g.name}/shape", mg.Mesh(geometry, material))
            if local is not None:
                self.set_transform(f"{self._robot}/{g.name}/shape", local)
        self.show_configuration(self._arm.neutral)

    def _primitive(self, g: pin.GeometryObject) -> tuple[Any, np.ndarray | None]:
        shape = g.geometry
        kind = type(shape).__name__
        if kind.startswith("BVHModel"):
            return _MeshGeometry(*simplified_mesh(g.meshPath, self._max_faces)), None
        if kind == "Box":
            return mg.Box(2.0 * np.asarray(shape.halfSide)), None
        if kind == "Cylinder":
            return mg.Cylinder(2.0 * shape.halfLength, shape.radius), _Y_UP_TO_Z_UP
        if kind == "Sphere":
            return mg.Sphere(shape.radius), None
        raise ParameterError(f"cannot draw geometry {g.name!r} of type {kind}")

    def _placements(self, q_arm: np.ndarray, which: Sequence[int] | None = None) -> list[np.ndarray]:
        q_full = self._arm.full_configuration(q_arm)
        pin.forwardKinematics(self._full, self._full_data, q_full)
        pin.updateGeometryPlacements(self._full, self._full_data, self._geometry, self._geometry_data)
        return [_matrix(self._geometry_data.oMg[i]) for i in (self._shown if which is None else which)]

    def show_configuration(self, q: Any) -> None:
        """Place the robot at the arm configuration ``q`` (n,) [rad] (the still picture)."""
        q = self._arm.check_configuration(q)
        for i, matrix in zip(self._shown, self._placements(q), strict=True):
            self.set_transform(f"{self._robot}/{self._geometry.geometryObjects[i].name}", matrix)

    def _set_camera(self, offset: Any | None = None) -> None:
        # meshcat's camera lives in a y-up frame: world (x, y, z) is (x, z, -y) there.
        x, y, z = self._arm.description.camera if offset is None else offset
        self.set_property("/Cameras/default/rotated/<object>", "position", [x, z, -y])
        # The grid lies at z = 0, through Baxter's torso (and under the Panda's and UR5's bases): hide it.
        self.set_property("/Grid", "visible", False)
        self.set_property("/Axes", "visible", False)

    def frame(self, points: Any, *, least_radius: float = 0.3) -> None:
        """Aim the camera at the task: the centre of ``points`` (n, 3) [m], all of them in view.

        meshcat 0.3.2's camera orbits a fixed target, the origin: the whole scene (``/meshcat``)
        is moved so that the task's centre is there. The camera stands beyond the task, seen
        from the robot's base (turned 30 degrees about the vertical, 35 degrees up: the arm
        works towards it, the robot behind the task), far enough for a sphere around the points
        (at least ``least_radius`` [m]) to fit in its 75 degree field of view.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        points = points[np.all(np.isfinite(points), axis=1)]
        if len(points) == 0:
            raise ParameterError("frame needs at least one finite point (n, 3)")
        low, high = points.min(axis=0), points.max(axis=0)
        center = (low + high) / 2.0
        radius = max(least_radius, float(np.linalg.norm(high - low)) / 2.0)
        outwards = center[:2] if np.hypot(*center[:2]) > 0.05 else np.asarray(self._arm.description.camera[:2], dtype=np.float64)
        heading = np.arctan2(outwards[1], outwards[0]) + np.radians(30.0 if outwards[1] <= 0 else -30.0)  # towards the front
        up = np.radians(35.0)
        direction = np.array([np.cos(heading) * np.cos(up), np.sin(heading) * np.cos(up), np.sin(up)])
        distance = 1.1 * radius / np.sin(np.radians(75.0 / 2.0))
        shift = np.eye(4)
        shift[:3, 3] = -center
        self.set_transform("", shift)
        self._set_camera(distance * direction / np.linalg.norm(direction))

    def add_line(self, name: str, points: Any, *, color: int = COLORS["reproduction"], width: float = 2.0) -> None:
        """A polyline through ``points`` (n, 3) [m] at ``lines/<name>``."""
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2 or not np.all(np.isfinite(points)):
            raise ParameterError(f"a line needs finite points of shape (n >= 2, 3), got {points.shape}")
        geometry = mg.PointsGeometry(points.T.astype(np.float32))
        self.set_object(f"lines/{name}", mg.Line(geometry, mg.LineBasicMaterial(color=color, linewidth=width)))

    def add_frame(self, name: str, position: Any, quaternion: Any, *, size: float = 0.08) -> None:
        """A coordinate triad (x red, y green, z blue) of ``size`` [m] at a pose, at ``frames/<name>``."""
        self.set_object(f"frames/{name}", mg.triad(size))
        self.set_transform(f"frames/{name}", _pose_matrix(position, quaternion))

    def add_plane(self, name: str, center: Any, axes: Any, size: tuple[float, float], *, color: int = 0xD8C9A8) -> None:
        """A thin box (a table top) centred at ``center`` (3,) [m] spanned by ``axes`` (3, 2)."""
        axes = np.asarray(axes, dtype=np.float64)
        matrix = np.eye(4)
        matrix[:3, :3] = np.column_stack([axes[:, 0], axes[:, 1], np.cross(axes[:, 0], axes[:, 1])])
        matrix[:3, 3] = np.asarray(center, dtype=np.float64) - 0.006 * matrix[:3, 2]
        self.set_object(f"table/{name}", mg.Mesh(mg.Box([size[0], size[1], 0.01]), mg.MeshPhongMaterial(color=color)))
        self.set_transform(f"table/{name}", matrix)

    def add_prop(self, prop: Prop) -> None:
        """A task prop (:class:`robots.scene_props.Prop`) at ``props/<name>``; a carried one follows the gripper (:meth:`animate`)."""
        if prop.shape == "box":
            geometry, local = mg.Box(list(prop.size)), None
        elif prop.shape == "cylinder":  # meshcat's cylinder lies along its y axis, the prop's along z
            geometry, local = mg.Cylinder(prop.size[0], prop.size[1]), _Y_UP_TO_Z_UP
        else:
            raise ParameterError(f"a prop is a box or a cylinder, got {prop.shape!r}")
        self.set_object(f"props/{prop.name}/shape", mg.Mesh(geometry, mg.MeshPhongMaterial(color=prop.color)))
        if local is not None:
            self.set_transform(f"props/{prop.name}/shape", local)
        self.set_transform(f"props/{prop.name}", prop.pose)
        if prop.carried:
            self._carried.append(prop)

    def carried_transforms(self, position: Any, quaternion: Any) -> list[tuple[str, np.ndarray]]:
        """``(path, 4x4)`` of each carried prop with the gripper at a pose (for :meth:`set_transform`)."""
        gripper = _pose_matrix(position, quaternion)
        return [(f"props/{prop.name}", gripper @ prop.grip) for prop in self._carried]

    def set_text(self, section: str, key: str, text: str, *, color: int | None = None, state: str = "") -> None:
        """One line of the page text (:mod:`robots.scene_page`): ``section`` (title, runs, legend), a ``key`` per line.

        ``color`` (0xRRGGBB) draws a swatch before the text; ``state`` (``"failed"``,
        ``"running"``) styles it. A later call with the same key replaces the line.
        """
        self._commands.append(text_command(section, key, text, color=color, state=state))

    def move_frame(self, name: str, position: Any, quaternion: Any) -> None:
        """Move the triad ``frames/<name>`` (:meth:`add_frame`) to a pose."""
        self.set_transform(f"frames/{name}", _pose_matrix(position, quaternion))

    def link_transforms(self, q: Any) -> list[tuple[str, np.ndarray]]:
        """``(path, 4x4)`` of each link that moves with the arm, at the arm configuration ``q`` (n,) [rad]."""
        names = [self._geometry.geometryObjects[i].name for i in self._moving]
        return [(f"{self._robot}/{name}", matrix) for name, matrix in zip(names, self._placements(q, self._moving), strict=True)]

    def animate(self, reports: Sequence[PlaybackReport], *, goal_frame: str | None = "goal", repetitions: int = 1000,
                carried_from: int = 0) -> None:  # fmt: skip
        """Animate the robot through the playbacks, one after the other (and the goal frame).

        The reports' ticks are sampled at the scene's ``fps``; the animation starts playing
        when the page opens, and loops ``repetitions`` times. Carried props (:meth:`add_prop`)
        follow the gripper from the report ``carried_from`` on (before it, the approach to the
        start, they wait at their start pose).
        """
        if not reports:
            raise ParameterError("animate needs at least one playback report")
        animation = Animation(default_framerate=self._fps)
        frame = 0
        for index, report in enumerate(reports):
            stride = max(1, int(round(1.0 / (self._fps * report.dt))))
            rows = list(range(0, len(report.t), stride))
            if rows[-1] != len(report.t) - 1:
                rows.append(len(report.t) - 1)
            for row in rows:
                moved = self.link_transforms(report.q[row])
                if index >= carried_from:
                    moved += self.carried_transforms(report.position[row], report.quaternion[row])
                else:
                    moved += [(f"props/{prop.name}", prop.pose) for prop in self._carried]
                if goal_frame is not None:
                    moved.append((f"frames/{goal_frame}", _pose_matrix(report.goal_position[row], report.goal_quaternion[row])))
                for path, matrix in moved:
                    with animation.at_frame(_PathHolder(self._path(path)), frame) as f:
                        f.set_transform(matrix)
                frame += 1
        self._animation_frames = frame
        self._record(meshcat.commands.SetAnimation(animation, play=True, repetitions=int(repetitions)))

    @property
    def animation_seconds(self) -> float:
        """Length of the recorded animation [s] (0 before :meth:`animate`)."""
        return self._animation_frames / self._fps

    # --- output ----------------------------------------------------------------------------
    def html(self, title: str | None = None) -> str:
        """The standalone HTML page (:mod:`robots.scene_page`): meshcat's viewer script and every recorded command."""
        script = _VIEWER_JS.read_text(encoding="utf-8")
        blobs = [base64.b64encode(umsgpack.packb(c)).decode("ascii") for c in self._commands]
        return standalone_page(title or self.page_title, script, blobs)

    @property
    def page_title(self) -> str:
        """The browser tab's title: ``cdsp: <arm> playback``."""
        return f"cdsp: {self._arm.title} playback".replace("cdsp: the ", "cdsp: ")

    def save_html(self, path: str | os.PathLike[str], *, title: str | None = None) -> Path:
        """Write :meth:`html` to ``path`` atomically; returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        page = self.html(title)
        with replacing(path) as tmp:
            tmp.write_text(page, encoding="utf-8")
        return path

    def send(self, visualizer: meshcat.Visualizer) -> None:
        """Replay every recorded command to a live meshcat visualizer."""
        for command in self._commands:
            send_command(visualizer, command)

    def flush(self, visualizer: meshcat.Visualizer) -> None:
        """Send the commands recorded since the last flush to a live visualizer, and forget them.

        What the live view (:mod:`robots.live_view`) streams with: a long run records thousands
        of transforms, which the scene need not keep (it is then no longer a whole scene to
        :meth:`save_html`).
        """
        self.send(visualizer)
        self._commands.clear()


def text_command(section: str, key: str, text: str, *, color: int | None = None, state: str = "") -> dict[str, Any]:
    """The meshcat command of one line of the page text (:meth:`PlaybackScene.set_text`), lowered."""
    if section not in SECTIONS or not key or "/" in key:
        raise ParameterError(f"page text goes into {', '.join(SECTIONS)} under a key without '/', got {section!r}, {key!r}")
    value = {"text": str(text), "color": "" if color is None else f"#{int(color):06x}", "state": state}
    path = meshcat.path.Path(tuple(p for p in f"{OVERLAY_PATH}/{section}/{key}".split("/") if p))
    return meshcat.commands.SetProperty("overlay", value, path).lower()


def send_command(visualizer: meshcat.Visualizer, command: dict[str, Any]) -> None:
    """Send one lowered command (:func:`text_command`) to a live visualizer."""
    visualizer.window.send(_Lowered(command))


class _PathHolder:
    """The one attribute ``Animation.at_frame`` reads from a visualizer."""

    def __init__(self, path: meshcat.path.Path) -> None:
        self.path = path


def _pose_matrix(position: Any, quaternion: Any) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, :3] = quat.to_matrix(quaternion)
    matrix[:3, 3] = position
    return matrix


def live_visualizer(timeout: float = 20.0, *, page: str | None = None) -> tuple[meshcat.Visualizer, subprocess.Popen]:
    """Start a meshcat server bound to 127.0.0.1 and connect a visualizer to it.

    meshcat's own ``Visualizer()`` starts a server whose web port listens on every
    interface; this one listens on the loopback interface only. Open ``visualizer.url()`` in
    a browser on this machine. Stop the server with ``process.terminate()``; it also stops by
    itself when the process that started it is gone (killed before it could stop it).

    Args:
        timeout: [s] for the server to start.
        page: the HTML page the server shows at its URL (:func:`robots.scene_page.live_page`:
            the page text beside meshcat's viewer); default meshcat's own.

    Returns:
        ``(visualizer, server_process)``.

    Raises:
        ParameterError: the server did not start.
    """
    process = subprocess.Popen(
        [sys.executable, "-u", "-c", _LOOPBACK_SERVER],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    process.stdin.write((page or "").encode("utf-8"))
    process.stdin.close()
    zmq_url = None
    ready, _, _ = select.select([process.stdout], [], [], timeout)
    if ready:
        line = process.stdout.readline().decode("utf-8").strip()
        if line.startswith("zmq_url="):
            zmq_url = line.split("=", 1)[1]
    if zmq_url is None:
        process.kill()
        process.wait()
        raise ParameterError(f"the meshcat server did not start within {timeout} s")
    process.stdout.readline()  # web_url=
    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL: the caller says where it is
        visualizer = meshcat.Visualizer(zmq_url=zmq_url)
    return visualizer, process


# A meshcat server whose tornado application listens on 127.0.0.1 only, shows the page read
# from stdin (if any) at /static/, and stops when its parent is gone.
_LOOPBACK_SERVER = r"""
import os
import sys

import tornado.ioloop
import tornado.web
from meshcat.servers import zmqserver

PAGE = sys.stdin.read()
PARENT = os.getppid()

class LoopbackApplication(tornado.web.Application):
    def listen(self, port, address="127.0.0.1", **kwargs):
        return super().listen(port, address="127.0.0.1", **kwargs)

class PageHandler(tornado.web.RequestHandler):
    def get(self):
        self.set_header("Cache-Control", "no-store")
        self.write(PAGE)

class LoopbackBridge(zmqserver.ZMQWebSocketBridge):
    def make_app(self):
        app = super().make_app()
        app.__class__ = LoopbackApplication
        if PAGE:  # added handlers come before the constructor's (meshcat's own /static/ files)
            app.add_handlers(r".*", [(r"/static/(?:index\.html)?", PageHandler)])
        return app

def watch_parent():
    if os.getppid() != PARENT:
        os._exit(0)

bridge = LoopbackBridge(host="127.0.0.1")
tornado.ioloop.PeriodicCallback(watch_parent, 500).start()
print("zmq_url=" + bridge.zmq_url, flush=True)
print("web_url=" + bridge.web_url, flush=True)
bridge.run()
"""
