r"""A MuJoCo rigid-body quadrotor that the same force laws fly unchanged.

The paper models the UAV as a double integrator; this plant is a 1.2 kg X-frame
quadrotor (MJCF written here, physics at 1 kHz) with four rotors, per-rotor thrust
limits and rotor drag torque, driven by a cascaded flight controller:

1. commanded acceleration ``u`` (what the double integrator takes; planar
   scenarios add an altitude hold) → desired thrust vector
   ``f = m (u + g e_z)``, tilt limited;
2. thrust vector → attitude setpoint ``R_d = [b1 b2 b3]`` with ``b3 = f/‖f‖`` and
   the yaw held;
3. a geometric attitude controller on SO(3) (Lee, Leok & McClamroch 2010):
   ``M = J(−k_R e_R − k_Ω e_Ω) + Ω × JΩ`` with ``e_R = ½ vee(R_dᵀR − RᵀR_d)``;
4. ``(T, M)`` → rotor thrusts through the X mixer, saturated to ``[0, T_max]``.

Obstacles come from the scenario's barriers (half-space → wall box, sphere →
sphere, vertical cylinder → pole); contacts between the airframe and them are
reported by :attr:`MujocoQuadrotor.in_contact`. A first-person camera on the
airframe looks towards the first obstacle and renders offscreen
(``MUJOCO_GL=egl``, set here unless already set).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
from numba import njit
from numpy.typing import ArrayLike

from safeteleop import validation
from safeteleop.law.cbf.barriers import Barrier, HalfSpace, Sphere, VerticalCylinder
from safeteleop.validation import FloatArray

GRAVITY = 9.81


#: Radius of each rotor disc, m.
ROTOR_RADIUS_M = 0.06


@dataclass(frozen=True)
class QuadrotorParams:
    """Airframe and controller parameters.

    Parameters
    ----------
    arm_m : float
        Centre-to-rotor distance, m.
    max_thrust_n : float
        Thrust limit of each rotor, N.
    drag_torque_m : float
        Rotor drag torque per newton of thrust (yaw moment arm), m.
    max_tilt_deg : float
        Largest tilt the position layer asks for, degrees.
    attitude_bandwidth : float
        Natural frequency of the attitude loop, rad/s (``k_R = ω²``, ``k_Ω = 2ζω``).
    attitude_damping : float
        Damping ratio ``ζ`` of the attitude loop.
    altitude_gain : float
        Altitude hold bandwidth for planar scenarios, 1/s (critically damped).
    timestep_s : float
        Physics step, s.
    """

    arm_m: float = 0.17
    max_thrust_n: float = 8.0
    drag_torque_m: float = 0.016
    max_tilt_deg: float = 35.0
    attitude_bandwidth: float = 40.0
    attitude_damping: float = 0.8
    altitude_gain: float = 4.0
    timestep_s: float = 0.001

    @property
    def airframe_radius_m(self) -> float:
        """The radius of the airframe around its centre: arm plus rotor disc, m."""
        return self.arm_m + ROTOR_RADIUS_M

    def __post_init__(self) -> None:
        for name in (
            "arm_m",
            "max_thrust_n",
            "drag_torque_m",
            "attitude_bandwidth",
            "attitude_damping",
            "altitude_gain",
            "timestep_s",
        ):
            validation.positive(name, getattr(self, name))
        if not 0.0 < self.max_tilt_deg < 90.0:
            raise ValueError(f"max_tilt_deg must be in (0, 90), got {self.max_tilt_deg!r}")


def _frame(forward: np.ndarray) -> str:
    """``xyaxes`` of a camera looking along ``forward`` with z up."""
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(up, -forward)
    x /= np.linalg.norm(x)
    return " ".join(f"{c:.6f}" for c in (*x, *up))


def _obstacle_xml(barrier: Barrier, index: int, anchor: np.ndarray) -> str:
    material = 'material="obstacle"'
    if isinstance(barrier, HalfSpace):
        n = np.zeros(3)
        n[: barrier.dim] = barrier.normal
        scale = float(np.linalg.norm(n))
        n_hat = n / scale
        # The plane nᵀp + c = 0 nearest the anchor; the box fills the unsafe side.
        distance = (float(n @ anchor) + barrier.offset) / scale
        foot = anchor - distance * n_hat
        helper = np.array([0.0, 0.0, 1.0]) if abs(n_hat[2]) < 0.9 else np.array([1.0, 0, 0])
        along = np.cross(helper, n_hat)
        along /= np.linalg.norm(along)
        if abs(n_hat[2]) < 0.9:
            foot[2] = 3.0  # a wall standing on the floor, 6 m high
            size = "20 0.1 3"
        else:
            size = "20 0.1 20"
        centre = foot - 0.1 * n_hat
        axes = " ".join(f"{c:.6f}" for c in (*along, *(-n_hat)))
        return (
            f'<geom name="obstacle{index}" type="box" size="{size}" '
            f'pos="{centre[0]:.6f} {centre[1]:.6f} {centre[2]:.6f}" xyaxes="{axes}" '
            f"{material}/>"
        )
    if isinstance(barrier, Sphere):
        c = np.zeros(3)
        c[: barrier.dim] = barrier.center
        if barrier.dim == 2:
            c[2] = anchor[2]
        return (
            f'<geom name="obstacle{index}" type="sphere" size="{barrier.radius}" '
            f'pos="{c[0]} {c[1]} {c[2]}" {material}/>'
        )
    if isinstance(barrier, VerticalCylinder):
        x, y = barrier.center_xy
        return (
            f'<geom name="obstacle{index}" type="cylinder" size="{barrier.radius} 5" '
            f'pos="{x} {y} 5" {material}/>'
        )
    raise ValueError(f"barriers[{index}] has no MuJoCo shape: {barrier!r}")


def model_xml(
    barriers: Sequence[Barrier],
    start: np.ndarray,
    forward: np.ndarray,
    params: QuadrotorParams,
    camera_size: tuple[int, int],
) -> str:
    """Return the MJCF of the quadrotor among the scenario's obstacles.

    Parameters
    ----------
    barriers : sequence of Barrier
        Obstacles to build.
    start : numpy.ndarray
        ``(3,)`` start position (anchors the wall boxes).
    forward : numpy.ndarray
        ``(3,)`` unit direction the first-person camera looks along (body frame).
    params : QuadrotorParams
        Airframe.
    camera_size : tuple of int
        ``(width, height)`` of the offscreen buffer.

    Returns
    -------
    str
        The MJCF document.
    """
    a = params.arm_m / math.sqrt(2.0)
    rotors = [(a, a, -1), (-a, a, 1), (-a, -a, -1), (a, -a, 1)]
    rotor_xml = "\n".join(
        f'''      <geom type="capsule" fromto="0 0 0 {x:.4f} {y:.4f} 0" size="0.012" mass="0.05"
            material="frame"/>
      <geom type="cylinder" pos="{x:.4f} {y:.4f} 0.02" size="{ROTOR_RADIUS_M} 0.005" mass="0.05"
            material="rotor"/>
      <site name="rotor{i}" pos="{x:.4f} {y:.4f} 0.02"/>'''
        for i, (x, y, _) in enumerate(rotors)
    )
    motors = "\n".join(
        f'    <motor site="rotor{i}" gear="0 0 1 0 0 {d * params.drag_torque_m:.5f}" '
        f'ctrllimited="true" ctrlrange="0 {params.max_thrust_n}"/>'
        for i, (_, _, d) in enumerate(rotors)
    )
    obstacles = "\n".join(_obstacle_xml(b, i, start) for i, b in enumerate(barriers))
    width, height = camera_size
    return f'''<mujoco model="safeteleop_quadrotor">
  <option timestep="{params.timestep_s}" gravity="0 0 -{GRAVITY}" integrator="implicitfast"/>
  <visual>
    <global offwidth="{width}" offheight="{height}"/>
    <!-- No shadow maps and no multisampling: software (EGL/llvmpipe) rendering is 9×
         faster without them (7 ms instead of 68 ms a 320×240 frame here). -->
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.4 0.45 0.5"
             width="256" height="256"/>
    <texture name="bricks" type="2d" builtin="checker" rgb1="0.65 0.25 0.2"
             rgb2="0.85 0.45 0.35" width="64" height="64"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.9 0.95 1"
             width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="60 60"/>
    <material name="obstacle" texture="bricks" texrepeat="40 6"/>
    <material name="frame" rgba="0.15 0.15 0.15 1"/>
    <material name="rotor" rgba="0.9 0.6 0.1 0.8"/>
  </asset>
  <worldbody>
    <light pos="0 0 12" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="60 60 0.1" material="floor"/>
{obstacles}
    <body name="quadrotor" pos="{start[0]} {start[1]} {start[2]}">
      <freejoint name="root"/>
      <geom name="hull" type="box" size="0.08 0.08 0.03" mass="0.8" material="frame"/>
{rotor_xml}
      <camera name="fpv" pos="0 0 0.05" xyaxes="{_frame(forward)}" fovy="80"/>
    </body>
    <camera name="chase" mode="trackcom" pos="{start[0] - 3 * forward[0]:.3f}
            {start[1] - 3 * forward[1]:.3f} {start[2] + 1.5:.3f}"
            xyaxes="{_frame(forward)}"/>
  </worldbody>
  <actuator>
{motors}
  </actuator>
</mujoco>
'''


@njit(cache=True, error_model="numpy")
def _rotor_thrusts(
    quat, omega, a_cmd, mass, inertia, mixer_inv, max_tilt, k_R, k_W, max_thrust, out
):  # pragma: no cover - compiled
    """Cascaded controller: acceleration → thrust vector → attitude → rotor thrusts."""
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    R = np.empty((3, 3))
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - z * w)
    R[0, 2] = 2 * (x * z + y * w)
    R[1, 0] = 2 * (x * y + z * w)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - x * w)
    R[2, 0] = 2 * (x * z - y * w)
    R[2, 1] = 2 * (y * z + x * w)
    R[2, 2] = 1 - 2 * (x * x + y * y)
    f = np.empty(3)
    f[0] = mass * a_cmd[0]
    f[1] = mass * a_cmd[1]
    f[2] = mass * (a_cmd[2] + GRAVITY)
    if f[2] < 0.1 * mass * GRAVITY:
        f[2] = 0.1 * mass * GRAVITY
    horizontal = math.sqrt(f[0] * f[0] + f[1] * f[1])
    limit = f[2] * math.tan(max_tilt)
    if horizontal > limit:
        f[0] *= limit / horizontal
        f[1] *= limit / horizontal
    norm = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    b3 = f / norm
    # Yaw held at zero: b1 in the plane of b3 and the world x axis.
    # b2 = b3 × e_x (the heading direction e_x, yaw zero), then b1 = b2 × b3.
    b2 = np.empty(3)
    b2[0] = 0.0
    b2[1] = b3[2]
    b2[2] = -b3[1]
    b2 /= math.sqrt(b2[0] ** 2 + b2[1] ** 2 + b2[2] ** 2)
    b1 = np.empty(3)
    b1[0] = b2[1] * b3[2] - b2[2] * b3[1]
    b1[1] = b2[2] * b3[0] - b2[0] * b3[2]
    b1[2] = b2[0] * b3[1] - b2[1] * b3[0]
    Rd = np.empty((3, 3))
    for i in range(3):
        Rd[i, 0] = b1[i]
        Rd[i, 1] = b2[i]
        Rd[i, 2] = b3[i]
    E = Rd.T @ R - R.T @ Rd
    e_R = 0.5 * np.array([E[2, 1], E[0, 2], E[1, 0]])
    J_omega = inertia * omega
    gyro = np.array(
        [
            omega[1] * J_omega[2] - omega[2] * J_omega[1],
            omega[2] * J_omega[0] - omega[0] * J_omega[2],
            omega[0] * J_omega[1] - omega[1] * J_omega[0],
        ]
    )
    moment = inertia * (-k_R * e_R - k_W * omega) + gyro
    thrust = f[0] * R[0, 2] + f[1] * R[1, 2] + f[2] * R[2, 2]
    wrench = np.array([thrust, moment[0], moment[1], moment[2]])
    rotor = mixer_inv @ wrench
    for i in range(4):
        out[i] = min(max(rotor[i], 0.0), max_thrust)


class MujocoQuadrotor:
    """The quadrotor as a :class:`~safeteleop.loop.plants.Plant`.

    Parameters
    ----------
    barriers : sequence of Barrier
        Obstacles to build into the world.
    dim : int
        Scenario dimension (2: planar with altitude hold, 3: full).
    start : array_like
        Start position ``(dim,)`` (defines where the walls are drawn).
    altitude_m : float
        Flight altitude for planar scenarios, m.
    params : QuadrotorParams, optional
        Airframe and controller.
    camera_size : tuple of int
        ``(width, height)`` of first-person frames.
    """

    def __init__(
        self,
        barriers: Sequence[Barrier],
        dim: int,
        start: ArrayLike,
        altitude_m: float = 1.5,
        params: QuadrotorParams | None = None,
        camera_size: tuple[int, int] = (320, 240),
    ) -> None:
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        self.dim = dim
        self.params = params or QuadrotorParams()
        self.altitude_m = validation.positive("altitude_m", altitude_m)
        self.camera_size = camera_size
        start_position = validation.vectors("start", start, dim)
        anchor = self._world(start_position)
        gradient = np.zeros(3)
        gradient[:dim] = barriers[0].gradient(start_position)
        forward = -gradient
        forward[2] = 0.0
        if np.linalg.norm(forward) < 1e-9:
            forward = np.array([0.0, 1.0, 0.0])
        forward /= np.linalg.norm(forward)
        self.xml = model_xml(barriers, anchor, forward, self.params, camera_size)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self._body = self.model.body("quadrotor").id
        self.mass = float(self.model.body_subtreemass[self._body])
        self._inertia = np.array(self.model.body_inertia[self._body])
        self._is_airframe = np.asarray(self.model.geom_bodyid) == self._body
        self._is_obstacle = np.zeros(self.model.ngeom, dtype=bool)
        for i in range(len(barriers)):
            self._is_obstacle[self.model.geom(f"obstacle{i}").id] = True
        a = self.params.arm_m / math.sqrt(2.0)
        positions = [(a, a, -1), (-a, a, 1), (-a, -a, -1), (a, -a, 1)]
        mixer = np.array(
            [
                [1.0] * 4,
                [y for _, y, _ in positions],
                [-x for x, _, _ in positions],
                [d * self.params.drag_torque_m for _, _, d in positions],
            ]
        )
        self._mixer_inv = np.linalg.inv(mixer)
        omega = self.params.attitude_bandwidth
        self._k_R = omega * omega
        self._k_W = 2.0 * self.params.attitude_damping * omega
        self._steps_per: dict[float, int] = {}
        self._thrusts = np.zeros(4)
        self._renderer: mujoco.Renderer | None = None
        self.reset(start_position, np.zeros(dim))

    def _world(self, p: np.ndarray) -> np.ndarray:
        world = np.zeros(3)
        world[: self.dim] = p
        if self.dim == 2:
            world[2] = self.altitude_m
        return world

    @property
    def position(self) -> FloatArray:
        """Position of the airframe's centre of mass, first ``dim`` world axes, m."""
        return np.array(self.data.qpos[: self.dim])

    @property
    def velocity(self) -> FloatArray:
        """Measured velocity, first ``dim`` world axes, m/s."""
        return np.array(self.data.qvel[: self.dim])

    @property
    def tilt_deg(self) -> float:
        """Angle between the body z axis and the vertical, degrees."""
        _, x, y, _ = self.data.qpos[3:7]
        return math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y)))))

    @property
    def in_contact(self) -> bool:
        """Whether the airframe touches an obstacle now."""
        count = self.data.ncon
        if count == 0:
            return False
        pairs = self.data.contact.geom[:count]
        frame = self._is_airframe[pairs]
        obstacle = self._is_obstacle[pairs]
        return bool(np.any((frame[:, 0] & obstacle[:, 1]) | (frame[:, 1] & obstacle[:, 0])))

    def reset(self, position: ArrayLike, velocity: ArrayLike) -> None:
        """Place the UAV level at ``position`` moving at ``velocity``.

        Parameters
        ----------
        position : array_like
            ``(dim,)`` m.
        velocity : array_like
            ``(dim,)`` m/s.
        """
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:3] = self._world(validation.vectors("position", position, self.dim))
        self.data.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
        self.data.qvel[: self.dim] = validation.vectors("velocity", velocity, self.dim)
        mujoco.mj_forward(self.model, self.data)

    def step(self, u: FloatArray, dt: float, disturbance: FloatArray | None = None) -> None:
        """Fly ``dt`` seconds tracking the commanded acceleration ``u`` (m/s²).

        Parameters
        ----------
        u : numpy.ndarray
            ``(dim,)`` commanded acceleration, m/s².
        dt : float
            Duration, s (a whole number of physics steps).
        disturbance : numpy.ndarray, optional
            ``(dim,)`` disturbance acceleration, applied as a force on the airframe.
        """
        steps = self._steps_per.get(dt)
        if steps is None:
            steps = max(1, round(dt / self.params.timestep_s))
            self._steps_per[dt] = steps
        a_cmd = np.zeros(3)
        a_cmd[: self.dim] = u
        self.data.xfrc_applied[self._body, :] = 0.0
        if disturbance is not None:
            self.data.xfrc_applied[self._body, : self.dim] = self.mass * np.asarray(disturbance)
        tilt = math.radians(self.params.max_tilt_deg)
        for _ in range(steps):
            if self.dim == 2:
                gain = self.params.altitude_gain
                a_cmd[2] = (
                    gain * gain * (self.altitude_m - self.data.qpos[2])
                    - 2.0 * gain * self.data.qvel[2]
                )
            _rotor_thrusts(
                self.data.qpos[3:7],
                self.data.qvel[3:6],
                a_cmd,
                self.mass,
                self._inertia,
                self._mixer_inv,
                tilt,
                self._k_R,
                self._k_W,
                self.params.max_thrust_n,
                self._thrusts,
            )
            self.data.ctrl[:] = self._thrusts
            mujoco.mj_step(self.model, self.data)

    def pose(self, qpos: ArrayLike) -> None:
        """Put the model in the configuration ``qpos`` (position, attitude), for drawing.

        Parameters
        ----------
        qpos : array_like
            ``(model.nq,)`` MuJoCo configuration, as another copy's ``data.qpos``.
        """
        self.data.qpos[:] = validation.vectors("qpos", qpos, self.model.nq)
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)  # the cameras and lights follow

    def render(self, camera: str = "fpv") -> np.ndarray:
        """Return an RGB frame ``(height, width, 3)`` from ``camera`` (``fpv`` or ``chase``).

        Parameters
        ----------
        camera : str
            Camera name.

        Returns
        -------
        numpy.ndarray
            ``uint8`` image.
        """
        if self._renderer is None:
            width, height = self.camera_size
            self._renderer = mujoco.Renderer(self.model, height=height, width=width)
        self._renderer.update_scene(self.data, camera=camera)
        return np.array(self._renderer.render())

    def close(self) -> None:
        """Release the offscreen renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
