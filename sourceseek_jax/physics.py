"""The MJX quadrotor and its pure-JAX cascaded flight controller.

One control step holds a velocity set-point for ``EnvConfig.substeps`` physics
steps.  At every physics step the controller maps the set-point to four rotor
thrusts (velocity -> desired acceleration -> attitude and collective thrust
-> rotor mix, heading held) and MJX integrates the rigid body.
"""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from sourceseek_jax.config import EnvConfig

# MJX imports its optional Warp backend and prints to stdout when it is absent;
# keep that out of our command-line output.
with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx

GRAVITY_MPS2 = 9.81
#: The fields of ``mjx.Data`` that carry the quadrotor's state from one physics step to the next.
STATE_FIELDS = ("qpos", "qvel", "ctrl", "time")
_SPEED_FLAGS = (
    mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT | mujoco.mjtDisableBit.mjDSBL_EULERDAMP
)


@struct.dataclass
class ControllerParams:
    """Gains and the vehicle constants the controller needs, read off the model."""

    mass_kg: float
    inertia: jax.Array  # (3,) principal moments, kg m^2
    mix_inverse: jax.Array  # (4, 4) maps [thrust, tau_x, tau_y, tau_z] to rotor thrusts
    thrust_max_n: jax.Array  # (4,)
    kv: float = 4.0  # velocity loop, 1/s
    accel_max_xy: float = 6.0  # m/s^2, bounds the tilt to about 31 degrees
    accel_max_z: float = 5.0
    k_att: float = 144.0  # attitude stiffness (natural frequency 12 rad/s), 1/s^2
    k_rate: float = 19.0  # attitude damping, 1/s


class SceneError(ValueError):
    """A scene file that is missing, malformed, or not a quadrotor MJX can run."""


def load_model(scene_path: str | os.PathLike, physics_dt_s: float) -> mujoco.MjModel:
    """Loads and checks a quadrotor MJCF, applying the fast-stepping flags.

    Args:
      scene_path: MJCF file with one free-jointed body and four site thrust motors.
      physics_dt_s: physics time step that replaces the file's.

    Returns:
      The compiled model.

    Raises:
      SceneError: naming the file and the problem.
    """
    path = Path(scene_path)
    if not path.is_file():
        raise SceneError(f"scene file {path}: not found")
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except Exception as err:  # mujoco raises ValueError with a multi-line message
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise SceneError(f"scene file {path}: cannot be loaded ({first})") from None
    if model.njnt < 1 or model.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE or model.nq != 7:
        raise SceneError(f"scene file {path}: needs exactly one free joint (the drone), found nq={model.nq}")
    if model.nu != 4 or any(t != mujoco.mjtTrn.mjTRN_SITE for t in model.actuator_trntype):
        raise SceneError(f"scene file {path}: needs 4 site thrust actuators, found {model.nu} actuators")
    model.opt.timestep = physics_dt_s
    model.opt.disableflags |= int(_SPEED_FLAGS)
    # MJX's dense path factors the 6 x 6 mass matrix with LAPACK's potrf, an FFI
    # call that waits on XLA's CPU thread pool; with the worlds sharded over
    # several host devices, every pool thread can end up waiting and the step
    # deadlocks (seen at 3072 worlds per device).  The sparse path is plain JAX.
    model.opt.jacobian = mujoco.mjtJacobian.mjJAC_SPARSE
    return model


def check_scene(scene_path: str | os.PathLike, physics_dt_s: float) -> mujoco.MjModel:
    """``load_model`` plus what MJX and the controller need, checked up front.

    Raises:
      SceneError: naming the file and the problem (not a traceback from MJX).
    """
    model = load_model(scene_path, physics_dt_s)
    try:
        controller_params(model)
    except SceneError as err:
        raise SceneError(f"scene file {scene_path}: {str(err).removeprefix('scene: ')}") from None
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            mjx.put_model(model, device=jax.local_devices()[0])
    except Exception as err:  # NotImplementedError for unsupported geoms and collision pairs
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise SceneError(f"scene file {scene_path}: MJX cannot run this model ({first})") from None
    return model


def controller_params(model: mujoco.MjModel) -> ControllerParams:
    """Reads mass, inertia and the rotor geometry from the model."""
    body = int(model.jnt_bodyid[0])
    rotor_xy = np.stack([model.site_pos[model.actuator_trnid[i, 0], :2] - model.body_ipos[body, :2] for i in range(4)])
    yaw_gear = model.actuator_gear[:, 5]
    # Rows: collective thrust, roll torque (y * f), pitch torque (-x * f), yaw torque.
    mix = np.stack([np.ones(4), rotor_xy[:, 1], -rotor_xy[:, 0], yaw_gear])
    if abs(np.linalg.det(mix)) < 1e-9:
        raise SceneError("scene: the four rotors cannot produce independent thrust and torques")
    return ControllerParams(
        mass_kg=float(model.body_subtreemass[body]),
        inertia=jnp.asarray(model.body_inertia[body], jnp.float32),
        mix_inverse=jnp.asarray(np.linalg.inv(mix), jnp.float32),
        thrust_max_n=jnp.asarray(model.actuator_ctrlrange[:, 1], jnp.float32),
    )


def quat_to_mat(quat: jax.Array) -> jax.Array:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = quat
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotor_thrusts(
    params: ControllerParams, qpos: jax.Array, qvel: jax.Array, velocity_setpoint: jax.Array
) -> jax.Array:
    """Cascaded controller: world velocity set-point to four rotor thrusts (N).

    Args:
      params: controller constants.
      qpos: (7,) free-joint position and quaternion.
      qvel: (6,) world linear velocity and body angular velocity.
      velocity_setpoint: (3,) m/s in the world frame.

    Returns:
      (4,) rotor thrusts, clipped to the actuator range.
    """
    rot = quat_to_mat(qpos[3:7])
    velocity, omega_body = qvel[:3], qvel[3:6]
    accel = params.kv * (velocity_setpoint - velocity)
    horizontal = jnp.linalg.norm(accel[:2])
    accel_xy = accel[:2] * jnp.minimum(1.0, params.accel_max_xy / jnp.maximum(horizontal, 1e-6))
    accel_z = jnp.clip(accel[2], -params.accel_max_z, params.accel_max_z)
    force = params.mass_kg * jnp.concatenate([accel_xy, jnp.array([accel_z + GRAVITY_MPS2])])
    # Collective thrust that delivers the wanted vertical force at the current
    # tilt: projecting the force on the body axis instead lets a drone that
    # keeps turning sink a few cm per control step.
    thrust = jnp.maximum(force[2] / jnp.maximum(rot[2, 2], 0.5), 0.0)
    # Desired attitude: body z along the force, body x keeping heading 0.
    b3 = force / jnp.linalg.norm(force)
    b2 = jnp.cross(b3, jnp.array([1.0, 0.0, 0.0]))
    b2 = b2 / jnp.linalg.norm(b2)
    b1 = jnp.cross(b2, b3)
    rot_des = jnp.stack([b1, b2, b3], axis=1)
    err = 0.5 * (rot_des.T @ rot - rot.T @ rot_des)
    err_vee = jnp.array([err[2, 1], err[0, 2], err[1, 0]])
    torque = params.inertia * (-params.k_att * err_vee - params.k_rate * omega_body)
    thrusts = params.mix_inverse @ jnp.concatenate([thrust[None], torque])
    return jnp.clip(thrusts, 0.0, params.thrust_max_n)


class Quadrotor:
    """The MJX model, its controller, and a pure control-step function."""

    def __init__(self, config: EnvConfig):
        self.config = config
        self.mj_model = load_model(config.scene_path, config.physics_dt_s)
        # MJX places on jax.devices()[0] by default, which with several
        # processes belongs to process 0; each process keeps its own copy.
        device = jax.local_devices()[0]
        self.mjx_model = mjx.put_model(self.mj_model, device=device)
        self.params = controller_params(self.mj_model)
        self._template = mjx.make_data(self.mjx_model, device=device)

    def init_data(self, position: jax.Array) -> mjx.Data:
        """Physics state at rest, level, at ``position`` (metres)."""
        qpos = jnp.concatenate([position, jnp.array([1.0, 0.0, 0.0, 0.0])])
        return self._template.replace(qpos=qpos, qvel=jnp.zeros(6), ctrl=jnp.zeros(4))

    def control_step(self, data: mjx.Data, velocity_setpoint: jax.Array) -> mjx.Data:
        """Holds a velocity set-point for one control period.

        Only ``STATE_FIELDS`` change: every ``mjx.step`` recomputes the rest of
        ``data`` from them (contacts and constraints are off, no actuator has
        dynamics), so the physics loop carries those few arrays, not the whole
        ``mjx.Data``, and the other fields keep ``data``'s values.
        """

        def physics_step(carried, _):
            qpos, qvel, _, time = carried
            ctrl = rotor_thrusts(self.params, qpos, qvel, velocity_setpoint)
            stepped = mjx.step(self.mjx_model, data.replace(qpos=qpos, qvel=qvel, ctrl=ctrl, time=time))
            return tuple(getattr(stepped, f) for f in STATE_FIELDS), None

        start = tuple(getattr(data, f) for f in STATE_FIELDS)
        carried, _ = jax.lax.scan(physics_step, start, None, length=self.config.substeps)
        return data.replace(**dict(zip(STATE_FIELDS, carried, strict=True)))
