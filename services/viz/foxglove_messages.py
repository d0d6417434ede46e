"""stereonav's state as standard Foxglove messages (pure functions, no I/O).

| topic                     | Foxglove schema   | built by                 | from                      |
|---------------------------|-------------------|--------------------------|---------------------------|
| /map                      | SceneUpdate       | :func:`map_scene`        | MapNodes + the floor plan |
| /world                    | SceneUpdate       | :func:`world_scene`      | the world's 3D segments   |
| /tf                       | FrameTransform    | :func:`frame_transform`  | Odometry, TruthPose       |
| /robots/<id>/pose(_true)  | PoseInFrame       | :func:`pose_in_frame`    | Odometry, TruthPose       |
| /robots/<id>/camera       | CompressedImage   | :func:`camera_image`     | StereoFrame's left image  |
|                           |                   | :func:`blank_camera`     | (else a black 640 × 480)  |
| /robots/<id>/scene        | ImageAnnotations  | :func:`lines_annotation` | NavigationStepReport      |
| /robots/<id>/match        | ImageAnnotations  | :func:`lines_annotation` | report + reference model  |

Frames: ``map`` is the world frame (DESIGN §2, z up); ``<robot>`` is the robot's estimated
(odometry) pose in it and ``<robot>/true`` its true pose. The image annotations are in pixels
of the 640 × 480 camera (origin top-left), drawn over the robot's left camera image where
its frames are on the bus (sensor mode images, a real camera), else over a black frame of the
same size so that Foxglove's Image panel has an image to lay them on.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from foxglove.messages import (
    Color,
    CompressedImage,
    FrameTransform,
    ImageAnnotations,
    LinePrimitive,
    LinePrimitiveLineType,
    Point2,
    Point3,
    PointsAnnotation,
    PointsAnnotationType,
    Pose,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextAnnotation,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from shared.bus.schemas import MapNodes

MAP_FRAME = "map"
SCENE_BLUE = Color(r=0.25, g=0.55, b=1.0, a=1.0)
MODEL_RED = Color(r=1.0, g=0.2, b=0.2, a=1.0)
_WALL_GREY = Color(r=0.6, g=0.6, b=0.6, a=1.0)
_EDGE_ORANGE = Color(r=1.0, g=0.6, b=0.1, a=1.0)
_NODE_BLUE = Color(r=0.2, g=0.45, b=0.9, a=1.0)
_WHITE = Color(r=1.0, g=1.0, b=1.0, a=1.0)
_WORLD_GREEN = Color(r=0.3, g=0.85, b=0.5, a=0.6)


def timestamp(time_ns: int) -> Timestamp:
    sec, nsec = divmod(int(time_ns), 1_000_000_000)
    return Timestamp(sec, nsec)


def yaw_quaternion(theta_rad: float) -> Quaternion:
    """The rotation by `theta_rad` about z (REP-103 heading)."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(theta_rad / 2.0), w=math.cos(theta_rad / 2.0))


def _points3(xyz: np.ndarray) -> list[Point3]:
    return [Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in np.asarray(xyz, float)]


def _line_list(segments_m: np.ndarray, color: Color, thickness: float) -> LinePrimitive:
    """(N, 2, 3) segments as one LINE_LIST (thickness in pixels, scale invariant)."""
    return LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=thickness,
                         scale_invariant=True, points=_points3(segments_m.reshape(-1, 3)),
                         color=color)


def floor_plan_walls(segments_m: np.ndarray, labels: np.ndarray, wall_label: int,
                     max_z_m: float = 0.05) -> np.ndarray:
    """The floor-plan outline: wall segments lying on the floor, (W, 2, 3) m at z = 0."""
    seg = np.asarray(segments_m, float)
    on_floor = (np.asarray(labels) == wall_label) & (np.abs(seg[:, :, 2]).max(axis=1) <= max_z_m)
    walls = seg[on_floor].copy()
    walls[:, :, 2] = 0.0
    return walls


def map_scene(nodes: MapNodes, walls_m: np.ndarray, time_ns: int) -> SceneUpdate:
    """/map: the floor plan's walls, the nodes (at their believed poses, labelled) and edges."""
    ts = timestamp(time_ns)
    xy = {n.node_id: (n.x_m, n.y_m) for n in nodes.nodes}
    edges = np.array([[[*xy[a], 0.02], [*xy[b], 0.02]] for a, b in nodes.edges], float)
    entities = [
        SceneEntity(timestamp=ts, frame_id=MAP_FRAME, id="floor_plan",
                    lines=[_line_list(walls_m, _WALL_GREY, 2.0)] if len(walls_m) else []),
        SceneEntity(timestamp=ts, frame_id=MAP_FRAME, id="edges",
                    lines=[_line_list(edges, _EDGE_ORANGE, 1.5)] if len(edges) else []),
        SceneEntity(
            timestamp=ts, frame_id=MAP_FRAME, id="nodes",
            spheres=[SpherePrimitive(pose=Pose(position=Vector3(x=n.x_m, y=n.y_m, z=0.02),
                                               orientation=yaw_quaternion(n.theta_rad)),
                                     size=Vector3(x=0.12, y=0.12, z=0.12), color=_NODE_BLUE)
                     for n in nodes.nodes],
            texts=[TextPrimitive(pose=Pose(position=Vector3(x=n.x_m, y=n.y_m, z=0.25),
                                           orientation=yaw_quaternion(0.0)),
                                 billboard=True, font_size=14.0, scale_invariant=True,
                                 color=_WHITE, text=str(n.node_id))
                   for n in nodes.nodes],
        ),
    ]
    return SceneUpdate(entities=entities)


def world_scene(segments_m: np.ndarray, time_ns: int) -> SceneUpdate:
    """/world: every 3D segment of the wire-frame world as one line list."""
    return SceneUpdate(entities=[SceneEntity(
        timestamp=timestamp(time_ns), frame_id=MAP_FRAME, id="world",
        lines=[_line_list(np.asarray(segments_m, float), _WORLD_GREEN, 1.0)])])


def frame_transform(child_frame: str, x_m: float, y_m: float, theta_rad: float,
                    time_ns: int) -> FrameTransform:
    """map -> `child_frame`: the robot's pose in the map."""
    return FrameTransform(timestamp=timestamp(time_ns), parent_frame_id=MAP_FRAME,
                          child_frame_id=child_frame,
                          translation=Vector3(x=x_m, y=y_m, z=0.0),
                          rotation=yaw_quaternion(theta_rad))


def pose_in_frame(x_m: float, y_m: float, theta_rad: float, time_ns: int) -> PoseInFrame:
    return PoseInFrame(timestamp=timestamp(time_ns), frame_id=MAP_FRAME,
                       pose=Pose(position=Vector3(x=x_m, y=y_m, z=0.0),
                                 orientation=yaw_quaternion(theta_rad)))


_BLANK_PNG: dict[tuple[int, int], bytes] = {}


def blank_camera(frame_id: str, time_ns: int, size_px: tuple[int, int] = (640, 480)
                 ) -> CompressedImage:
    """A black camera frame (PNG, encoded once per size): what the annotations are drawn on."""
    png = _BLANK_PNG.get(size_px)
    if png is None:
        ok, buf = cv2.imencode(".png", np.zeros((size_px[1], size_px[0]), np.uint8))
        assert ok
        png = _BLANK_PNG[size_px] = buf.tobytes()
    return CompressedImage(timestamp=timestamp(time_ns), frame_id=frame_id, data=png,
                           format="png")


def camera_image(frame_id: str, grey: np.ndarray, time_ns: int) -> CompressedImage:
    """A camera's (H, W) uint8 image as PNG (lossless: the pixels the front end saw)."""
    ok, buf = cv2.imencode(".png", grey)
    if not ok:  # a 2-D uint8 array always encodes
        raise ValueError(f"cv2.imencode refused a {grey.shape} {grey.dtype} image")
    return CompressedImage(timestamp=timestamp(time_ns), frame_id=frame_id,
                           data=buf.tobytes(), format="png")


def lines_annotation(lines_px: np.ndarray, color: Color, time_ns: int, label: str = "",
                     thickness_px: float = 1.0) -> ImageAnnotations:
    """(K, 4) image lines as one LINE_LIST points annotation, with an optional label."""
    ts = timestamp(time_ns)
    pts = [Point2(x=float(x), y=float(y))
           for x, y in np.asarray(lines_px, float).reshape(-1, 2)]
    texts = [TextAnnotation(timestamp=ts, position=Point2(x=8.0, y=20.0), text=label,
                            font_size=14.0, text_color=color,
                            background_color=Color(r=0.0, g=0.0, b=0.0, a=0.6))] if label else []
    return ImageAnnotations(
        points=[PointsAnnotation(timestamp=ts, type=PointsAnnotationType.LineList, points=pts,
                                 outline_color=color, thickness=thickness_px)] if pts else [],
        texts=texts)
