"""physics: the quadrotor's velocity controller holds altitude and reaches its set speeds; the substep loop
keeps the flight of stepping the whole mjx.Data."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sourceseek_jax.actions import DIRECTIONS
from sourceseek_jax.physics import Quadrotor, mjx, rotor_thrusts

pytestmark = pytest.mark.float_sensitive


@pytest.fixture(scope="module")
def quad(env_config):
    return Quadrotor(env_config)


@pytest.fixture(scope="module")
def fly(quad):
    """Flies one action for ``n`` control steps from 4 m up; returns the trajectory."""

    @jax.jit
    def run(velocity_setpoint, n_steps_dummy):
        data = quad.init_data(jnp.array([0.0, 0.0, 4.0]))

        def body(data, _):
            data = quad.control_step(data, velocity_setpoint)
            return data, (data.qpos[:3], data.qvel[:3])

        return jax.lax.scan(body, data, n_steps_dummy)[1]

    return lambda sp, n: run(jnp.asarray(sp, jnp.float32), jnp.zeros(n))


def test_hover_holds_altitude_for_5_s(fly, env_config):
    n = int(round(5.0 / env_config.control_period_s))
    pos, _ = fly(np.zeros(3), n)
    assert np.max(np.abs(np.asarray(pos)[:, 2] - 4.0)) < 0.1
    assert np.max(np.abs(np.asarray(pos)[:, :2])) < 0.1


@pytest.mark.parametrize("action", range(6))
def test_direction_actions_reach_set_speed_within_1_s(fly, env_config, action):
    speed = env_config.scaling_factor_mps
    n = int(round(1.0 / env_config.control_period_s))
    _, vel = fly(DIRECTIONS[action] * speed, n)
    final = np.asarray(vel)[-1]
    axis = int(np.argmax(np.abs(DIRECTIONS[action])))
    assert abs(final[axis] - DIRECTIONS[action][axis] * speed) < 0.15 * speed
    others = np.delete(final, axis)
    assert np.all(np.abs(others) < 0.1 * speed)


def test_circling_through_the_four_headings_holds_altitude(quad):
    # The horizontal searchers turn +x, +y, -x, -y; before the collective thrust
    # compensated the tilt this sank about 1.2 m in 8 s.
    @jax.jit
    def run():
        data = quad.init_data(jnp.array([0.0, 0.0, 2.0]))
        setpoints = jnp.array([[2.0, 0, 0], [0, 2.0, 0], [-2.0, 0, 0], [0, -2.0, 0]])

        def body(data, i):
            data = quad.control_step(data, setpoints[i % 4])
            return data, data.qpos[2]

        return jax.lax.scan(body, data, jnp.arange(40))[1]

    assert np.max(np.abs(np.asarray(run()) - 2.0)) < 0.1


def test_control_step_matches_stepping_the_whole_mjx_data(quad, env_config):
    # control_step carries only STATE_FIELDS through its substeps; stepping the whole mjx.Data with the
    # same controller must give the same flight.
    setpoint = jnp.array([1.5, -0.5, 0.3])

    def full_step(_, full):
        ctrl = rotor_thrusts(quad.params, full.qpos, full.qvel, setpoint)
        return mjx.step(quad.mjx_model, full.replace(ctrl=ctrl))

    @jax.jit
    def both():
        # Loops, not Python unrolled: 3 x substeps copies of mjx.step took half a minute to compile.
        data = quad.init_data(jnp.array([0.0, 0.0, 2.0]))
        full = jax.lax.fori_loop(0, 3 * env_config.substeps, full_step, data)
        data = jax.lax.fori_loop(0, 3, lambda _, d: quad.control_step(d, setpoint), data)
        return data, full

    carried, full = both()
    for field in ("qpos", "qvel", "ctrl", "time"):
        np.testing.assert_allclose(getattr(carried, field), getattr(full, field), rtol=1e-5, atol=1e-5)
    assert float(carried.qpos[0]) > 0.1  # it flew
