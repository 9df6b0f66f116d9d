"""An offline HTML animation of a plan: the robot's meshes (or primitives) moving in a browser.

The file is meshcat's viewer (three.js, inlined) with the scene and a keyframe animation
embedded: it opens from disk in any browser, no server. The scene is drawn by Pinocchio's
``MeshcatVisualizer`` into a recording window (:class:`_Recorder`) instead of a meshcat
server, and the commands are packed the way meshcat's own ``static_html`` packs them.

Geometry: for robots of example-robot-data the visual meshes of the collection (reduced to
the robot's joints like the model); for any other robot, primitives: a sphere at every joint
and a capsule from each joint to the next.
"""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np

import pga_casadi as pc

__all__ = ["write_animation", "visual_model", "FRAME_RATE"]

# meshcat draws in y-up three.js; Pinocchio's visualiser already sets its z-up camera.
#: frames per second of the animation (default of :func:`write_animation`)
FRAME_RATE = 30


class _Recorder:
    """A meshcat window that keeps the commands instead of sending them to a server."""

    def __init__(self):
        self.commands: list[bytes] = []

    def send(self, command):
        import umsgpack

        self.commands.append(umsgpack.packb(command.lower()))

    def html(self) -> str:
        import meshcat

        script = (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text()
        calls = "\n".join(
            "viewer.handle_command_bytearray(Uint8Array.from(atob('"
            + base64.b64encode(c).decode("ascii") + "'), c => c.charCodeAt(0)));"
            for c in self.commands)
        return ("<!DOCTYPE html>\n<html><head><meta charset=utf-8><title>plan</title></head>"
                "<body><div id=\"meshcat-pane\"></div>\n<script>" + script + "</script>\n"
                "<script>var viewer = new MeshCat.Viewer(document.getElementById("
                "\"meshcat-pane\"));\n" + calls + "\n</script><style>body {margin: 0;} "
                "#meshcat-pane {width: 100vw; height: 100vh; overflow: hidden;}</style>"
                "</body></html>\n")


def visual_model(robot: pc.RobotModel):
    """The Pinocchio model and visual geometry to draw ``robot`` with.

    The example-robot-data meshes if ``robot.name`` is one of the collection's robots with these
    joints (the collection's model reduced to them), primitives otherwise: a sphere at every
    joint and a capsule from each joint to the next.

    Parameters
    ----------
    robot : pga_casadi.RobotModel
        The robot.

    Returns
    -------
    model : pinocchio.Model
        A model whose configuration is ``robot.pinocchio_configuration(q)``.
    geometry : pinocchio.GeometryModel
        Its visual geometry.
    """
    import pinocchio as pin

    model = robot.pinocchio_model
    try:
        import example_robot_data as erd

        full = erd.load(robot.name)
    except Exception:  # not a robot of the collection: primitives
        full = None
    if full is not None:
        names = list(full.model.names)[1:]
        if set(robot.joint_names) <= set(names):
            lock = [full.model.getJointId(j) for j in names if j not in robot.joint_names]
            reduced, geometry = pin.buildReducedModel(full.model, full.visual_model, lock,
                                                      pin.neutral(full.model))
            if reduced.nq == model.nq:
                return reduced, geometry
    return model, _primitives(model)


def _primitives(model):
    """A sphere at every joint and a capsule to the next joint (radius from the chain size)."""
    import coal
    import pinocchio as pin

    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    origins = [data.oMi[j].translation for j in range(1, model.njoints)]
    reach = max(1e-3, max((np.linalg.norm(b - a) for a, b in zip(origins, origins[1:])),
                          default=0.3))
    radius = 0.06 * reach
    geometry = pin.GeometryModel()
    for j in range(1, model.njoints):
        ball = pin.GeometryObject(f"joint_{j}", j, pin.SE3.Identity(), coal.Sphere(1.5 * radius))
        ball.meshColor = np.array([0.9, 0.5, 0.1, 1.0])
        geometry.addGeometryObject(ball)
        children = [c for c in range(j + 1, model.njoints) if model.parents[c] == j]
        for c in children:
            offset = model.jointPlacements[c].translation
            length = float(np.linalg.norm(offset))
            if length < 1e-9:
                continue
            # capsule along z, centred between the joints, rotated onto the offset
            z = offset / length
            axis = np.cross([0.0, 0.0, 1.0], z)
            angle = np.arctan2(np.linalg.norm(axis), z[2])
            R = pin.exp3(axis / np.linalg.norm(axis) * angle) if np.linalg.norm(axis) > 1e-12 \
                else (np.eye(3) if z[2] > 0 else np.diag([1.0, -1.0, -1.0]))
            link = pin.GeometryObject(f"link_{j}_{c}", j, pin.SE3(R, offset / 2),
                                      coal.Capsule(radius, length))
            link.meshColor = np.array([0.6, 0.6, 0.7, 1.0])
            geometry.addGeometryObject(link)
    return geometry


def write_animation(robot: pc.RobotModel, t: np.ndarray, q: np.ndarray, path,
                    frame_rate: int = FRAME_RATE, boxes=()) -> Path:
    """Write the offline HTML animation of ``robot`` moving through ``q(t)`` to ``path``.

    The motion is resampled at ``frame_rate`` frames per second (linear interpolation) and
    played in a loop; the file opens from disk in a browser (module docstring). Missing
    directories are created.

    Parameters
    ----------
    robot : pga_casadi.RobotModel
        The robot (n joints), drawn by :func:`visual_model`.
    t : array_like, shape (m,)
        Increasing times [s].
    q : array_like, shape (m, n)
        Link positions at ``t`` [rad or m].
    path : str or pathlib.Path
        The HTML file to write.
    frame_rate : int
        Frames per second.
    boxes : sequence of (size, centre)
        Fixed boxes drawn in the scene (e.g. a table): ``size`` (3,) and ``centre`` (3,) in
        the base frame [m].

    Returns
    -------
    pathlib.Path
        The path written.

    Raises
    ------
    ValueError
        If ``q`` does not have the shape (len(t), n).
    """
    import meshcat
    from meshcat.animation import Animation
    from pinocchio.visualize import MeshcatVisualizer

    t = np.asarray(t, dtype=float).reshape(-1)
    q = np.asarray(q, dtype=float)
    if q.shape != (t.size, robot.n):
        raise ValueError(f"q must have shape ({t.size}, {robot.n}), got {q.shape}")
    model, geometry = visual_model(robot)
    recorder = _Recorder()
    viewer = meshcat.Visualizer(window=recorder)
    viz = MeshcatVisualizer(model, None, geometry)
    viz.initViewer(viewer=viewer)
    viz.loadViewerModel(rootNodeName=robot.name)
    frames = max(2, int(np.ceil((t[-1] - t[0]) * frame_rate)) + 1)
    times = np.linspace(t[0], t[-1], frames)
    samples = np.column_stack([np.interp(times, t, q[:, i]) for i in range(robot.n)])
    viz.display(robot.pinocchio_configuration(samples[0]))
    for i, (size, centre) in enumerate(boxes):
        import meshcat.geometry as geometry_
        import meshcat.transformations as transformations

        node = viewer[f"scene/box{i}"]
        node.set_object(geometry_.Box(list(np.asarray(size, dtype=float))),
                        geometry_.MeshLambertMaterial(color=0x8B6D4C, opacity=0.8))
        node.set_transform(transformations.translation_matrix(np.asarray(centre, dtype=float)))
    animation = Animation(default_framerate=frame_rate)
    for i, qi in enumerate(samples):
        with animation.at_frame(viewer, i) as frame:
            viz.viewer = frame  # Pinocchio places the bodies through viz.viewer[...]
            viz.display(robot.pinocchio_configuration(qi))
    viz.viewer = viewer
    viewer.set_animation(animation, play=True, repetitions=0)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(recorder.html())
    return path
