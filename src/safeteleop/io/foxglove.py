"""Foxglove well-known schemas in the logs: a run as Foxglove's 3-D panel shows it.

Beside the JSON channels of :mod:`safeteleop.io.recording`, a log of a flight among
obstacles carries, in Protobuf with the maintained ``foxglove-schemas-protobuf`` types:

- ``/foxglove/scene`` — ``foxglove.SceneUpdate``: the obstacles once (entity
  ``obstacles``, frame ``world``, kept for the whole log), and at every control step the
  UAV (entity ``uav``, frame ``uav``: a sphere of the airframe's size) with two arrows
  from its centre, the rendered force ``F`` (orange) and the CBF's ``F_ref`` (grey,
  translucent), :data:`ARROW_M_PER_MS2` metre per m/s²;
- ``/foxglove/tf`` — ``foxglove.FrameTransform`` ``world → uav`` at every control step;
- ``/foxglove/fpv`` — ``foxglove.CompressedImage`` (JPEG, frame ``fpv``): the MuJoCo
  first-person camera, when a run renders it (``reproduce --video``, ``fly --plant
  mujoco`` with its page open).

A planar scenario's plane is the world's x–y plane (z = 0). Open the file in Foxglove
(or Lichtblick), add a 3D panel, and follow frame ``uav`` or ``world``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from safeteleop.law.cbf.barriers import Barrier, HalfSpace, Sphere, VerticalCylinder
from safeteleop.validation import FloatArray

#: Arrow length per unit of force, in the logs and on the live page: metres per m/s².
ARROW_M_PER_MS2 = 1.0
#: How large a half-space is drawn (a wall): extent along the plane and height, m.
WALL_EXTENT_M, WALL_HEIGHT_M, WALL_THICKNESS_M = 20.0, 6.0, 0.05
#: A pole's drawn height, m.
POLE_HEIGHT_M = 10.0
#: The UAV's drawn diameter when it has no airframe radius (the point model), m.
POINT_DIAMETER_M = 0.1
#: The obstacles' colour, RGBA.
_OBSTACLE_RGBA = (0.6, 0.6, 0.65, 0.8)
#: No turn: the quaternion ``(x, y, z, w)`` of the identity.
_UPRIGHT = (0.0, 0.0, 0.0, 1.0)


def _padded(vector: FloatArray) -> FloatArray:
    out = np.zeros(3)
    values = np.asarray(vector, dtype=float)
    out[: min(3, values.shape[0])] = values[:3]
    return out


def _place(
    primitive: Any,
    position: FloatArray | None = None,
    orientation: tuple[float, float, float, float] = _UPRIGHT,
) -> None:
    """Set a primitive's pose: its centre (m; None: left unset) and its quaternion."""
    pose = primitive.pose
    if position is not None:
        pose.position.x, pose.position.y, pose.position.z = position
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = orientation


def _paint(primitive: Any, rgba: tuple[float, float, float, float]) -> None:
    """Set a primitive's colour."""
    primitive.color.r, primitive.color.g, primitive.color.b, primitive.color.a = rgba


def _turn_x_to(direction: FloatArray) -> tuple[float, float, float, float]:
    """Return the quaternion ``(x, y, z, w)`` turning +x onto ``direction`` (3,)."""
    norm = float(np.linalg.norm(direction))
    if norm == 0.0 or not math.isfinite(norm):
        return _UPRIGHT
    d = direction / norm
    w = 1.0 + d[0]  # cross(x̂, d) = (0, −d_z, d_y); the half-angle quaternion, unnormalised
    if w < 1e-12:  # pointing along −x: half a turn about z
        return (0.0, 0.0, 1.0, 0.0)
    q = np.array([0.0, -d[2], d[1], w])
    q /= np.linalg.norm(q)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


class FoxgloveScene:
    """The Foxglove channels of one log (see the module docstring).

    Parameters
    ----------
    geometry : sequence of Barrier
        The obstacles' shapes (not grown by the airframe).
    airframe_radius : float
        The UAV's radius, m (0: drawn as a small sphere).
    """

    def __init__(self, geometry: Sequence[Barrier], airframe_radius: float = 0.0) -> None:
        from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
        from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

        self.geometry = tuple(geometry)
        self.airframe_radius = float(airframe_radius)
        self._types = (SceneUpdate, FrameTransform, CompressedImage)

    def register(self, writer: Any) -> dict[str, int]:
        """Register the Protobuf schemas and channels on an MCAP ``writer``; return them."""
        from mcap_protobuf.schema import build_file_descriptor_set

        channels = {}
        for topic, kind in (
            ("/foxglove/scene", self._types[0]),
            ("/foxglove/tf", self._types[1]),
            ("/foxglove/fpv", self._types[2]),
        ):
            schema = writer.register_schema(
                name=kind.DESCRIPTOR.full_name,
                encoding="protobuf",
                data=build_file_descriptor_set(kind).SerializeToString(),
            )
            channels[topic] = writer.register_channel(
                topic=topic, message_encoding="protobuf", schema_id=schema
            )
        return channels

    def _update(self, stamp_ns: int, frame_id: str, entity_id: str) -> tuple[Any, Any]:
        """Return a new ``SceneUpdate`` and its one entity, stamped, in frame ``frame_id``."""
        update = self._types[0]()
        entity = update.entities.add()
        entity.timestamp.FromNanoseconds(stamp_ns)
        entity.frame_id = frame_id
        entity.id = entity_id
        return update, entity

    def obstacles(self, stamp_ns: int) -> bytes:
        """Return the ``SceneUpdate`` with the obstacles (kept: lifetime zero)."""
        update, entity = self._update(stamp_ns, "world", "obstacles")
        for barrier in self.geometry:
            if isinstance(barrier, HalfSpace):
                normal = _padded(barrier.normal)
                cube = entity.cubes.add()
                # The plane nᵀp + offset = 0 passes through −offset·n (n has unit norm).
                centre = -barrier.offset * normal
                if abs(normal[2]) < 0.5:  # a wall: from 1 m below the plane of flight up
                    centre = centre + [0.0, 0.0, WALL_HEIGHT_M / 2 - 1.0]
                _place(cube, centre, _turn_x_to(normal))
                cube.size.x, cube.size.y, cube.size.z = (
                    WALL_THICKNESS_M,
                    WALL_EXTENT_M,
                    WALL_HEIGHT_M,
                )
                _paint(cube, _OBSTACLE_RGBA)
            elif isinstance(barrier, Sphere):
                sphere = entity.spheres.add()
                _place(sphere, _padded(barrier.center))
                sphere.size.x = sphere.size.y = sphere.size.z = 2 * barrier.radius
                _paint(sphere, _OBSTACLE_RGBA)
            elif isinstance(barrier, VerticalCylinder):
                cylinder = entity.cylinders.add()
                _place(cylinder, _padded(barrier.center_xy))
                cylinder.size.x = cylinder.size.y = 2 * barrier.radius
                cylinder.size.z = POLE_HEIGHT_M
                cylinder.bottom_scale = cylinder.top_scale = 1.0
                _paint(cylinder, _OBSTACLE_RGBA)
        return bytes(update.SerializeToString())

    def transform(self, stamp_ns: int, position: FloatArray) -> bytes:
        """Return the ``FrameTransform`` ``world → uav`` at ``position`` (m)."""
        transform = self._types[1]()
        transform.timestamp.FromNanoseconds(stamp_ns)
        transform.parent_frame_id = "world"
        transform.child_frame_id = "uav"
        p = _padded(position)
        transform.translation.x, transform.translation.y, transform.translation.z = p
        transform.rotation.w = 1.0
        return bytes(transform.SerializeToString())

    def image(self, stamp_ns: int, jpeg: bytes) -> bytes:
        """Return the ``CompressedImage`` of one first-person frame (JPEG bytes)."""
        image = self._types[2]()
        image.timestamp.FromNanoseconds(stamp_ns)
        image.frame_id = "fpv"
        image.format = "jpeg"
        image.data = jpeg
        return bytes(image.SerializeToString())

    def uav(self, stamp_ns: int, F: FloatArray, F_ref: FloatArray) -> bytes:
        """Return the ``SceneUpdate`` of the UAV and its two force arrows (frame ``uav``)."""
        update, entity = self._update(stamp_ns, "uav", "uav")
        body = entity.spheres.add()
        _place(body)
        size = 2 * self.airframe_radius if self.airframe_radius > 0 else POINT_DIAMETER_M
        body.size.x = body.size.y = body.size.z = size
        _paint(body, (0.2, 0.45, 0.9, 0.9))
        for force, color in ((F_ref, (0.55, 0.55, 0.55, 0.5)), (F, (1.0, 0.55, 0.0, 1.0))):
            vector = _padded(force)
            length = float(np.linalg.norm(vector)) * ARROW_M_PER_MS2
            if not (math.isfinite(length) and length > 1e-6):
                continue
            arrow = entity.arrows.add()
            _place(arrow, orientation=_turn_x_to(vector))
            arrow.shaft_length = max(length - 0.08, 0.0)
            arrow.head_length = min(0.08, length)
            arrow.shaft_diameter, arrow.head_diameter = 0.03, 0.08
            _paint(arrow, color)
        return bytes(update.SerializeToString())


def jpeg(rgb: np.ndarray, quality: int = 80) -> bytes:
    """Return an RGB frame ``(height, width, 3)`` ``uint8`` as JPEG bytes (Pillow)."""
    import io

    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8)).save(
        buffer, format="JPEG", quality=quality
    )
    return buffer.getvalue()
