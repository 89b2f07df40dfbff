import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sourceseek_jax.config import EnvConfig
from sourceseek_jax.env import ACTION_DIRECTIONS, HOVER, SourceSeekEnv, clearance, observation_layout
from sourceseek_jax.physics import Quadrotor
from sourceseek_jax.wrappers import AutoResetVecEnv

from .conftest import make_forest

# Flight physics against thresholds (hover, set speeds, crashes): float results.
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
    _, vel = fly(ACTION_DIRECTIONS[action] * speed, n)
    final = np.asarray(vel)[-1]
    axis = int(np.argmax(np.abs(ACTION_DIRECTIONS[action])))
    assert abs(final[axis] - ACTION_DIRECTIONS[action][axis] * speed) < 0.15 * speed
    others = np.delete(final, axis)
    assert np.all(np.abs(others) < 0.1 * speed)


@pytest.fixture(scope="module")
def reset(env):
    return jax.jit(env.reset)  # compiled once: a reset run op by op costs seconds


def test_observation_layout_and_no_source(env, env_config, reset):
    state = reset(jax.random.key(0))
    layout = observation_layout(env_config)
    assert state.obs.shape == (env_config.obs_size,)
    assert sum(s.stop - s.start for s in layout.values()) == env_config.obs_size
    np.testing.assert_allclose(state.obs[layout["signal"]], state.metrics["signal"])
    np.testing.assert_allclose(state.obs[layout["altitude"]], env_config.start_altitude_m)
    depth = state.obs[layout["depth"]]
    assert np.all((depth >= 0) & (depth <= 1))
    # The same key gives the same world.
    again = reset(jax.random.key(0))
    assert np.array_equal(again.obs, state.obs)


def test_step_updates_history_and_horizon(env, env_config, reset):
    state = reset(jax.random.key(3))
    step_length = env_config.scaling_factor_mps * env_config.control_period_s
    expected_n = np.ceil(env_config.horizon_factor * float(state.metrics["distance_m"]) / step_length)
    assert int(state.max_steps) == min(expected_n, env_config.max_episode_steps)
    layout = observation_layout(env_config)
    first_signal = float(state.obs[0])
    state = jax.jit(env.step)(state, jnp.int32(0))
    assert float(state.obs[layout["signal_history"]][0]) == pytest.approx(first_signal)
    one_hot = np.asarray(state.obs[layout["action_history"]]).reshape(env_config.history_length, 7)
    assert one_hot[0, 0] == 1 and one_hot[0].sum() == 1 and one_hot[1:].sum() == 0
    assert int(state.step_count) == 1


def test_truncation_after_n_steps():
    env = SourceSeekEnv(EnvConfig(num_trees=0, max_episode_steps=3))
    state = jax.jit(env.reset)(jax.random.key(0))
    step = jax.jit(env.step)
    flags = []
    for _ in range(3):
        state = step(state, jnp.int32(HOVER))
        flags.append((bool(state.terminated), bool(state.truncated)))
    assert flags == [(False, False), (False, False), (False, True)]


def test_goal_terminates_with_goal_reward():
    cfg = EnvConfig(num_trees=0, min_source_distance_m=0.0, goal_radius_m=50 / 2 - 1e-3, arena_size_m=50.0)
    env = SourceSeekEnv(cfg)
    state = jax.jit(env.step)(jax.jit(env.reset)(jax.random.key(0)), jnp.int32(HOVER))
    assert bool(state.terminated) and float(state.metrics["success"]) == 1.0
    assert float(state.metrics["reward_goal"]) == 1000.0


def test_flying_into_the_ground_is_a_collision():
    env = SourceSeekEnv(EnvConfig(num_trees=0))
    state = jax.jit(env.reset)(jax.random.key(0))
    step = jax.jit(env.step)
    for _ in range(20):
        state = step(state, jnp.int32(5))  # -z
        if bool(state.terminated):
            break
    assert float(state.metrics["hit_ground"]) == 1.0 and float(state.metrics["collision"]) == 1.0
    assert float(state.reward) == pytest.approx(-100.0 - 0.001 * float(state.metrics["distance_m"]))
    # The clearance of the state the step ended in: below the drone's radius, past the ground.
    assert float(state.clearance_m) == float(state.metrics["clearance_m"]) < 0.0
    assert float(state.clearance_m) == pytest.approx(float(state.data.qpos[2]) - 0.25, abs=1e-5)


@pytest.fixture(scope="module")
def worlds(env):
    """The 64 worlds of ``env`` batched, with their reset and step compiled once for the tests below."""
    vec = AutoResetVecEnv(env)
    return vec, jax.jit(vec.reset), jax.jit(vec.step)


def test_no_nan_over_1000_random_steps_in_64_worlds(worlds):
    vec, _, _ = worlds

    @jax.jit
    def rollout(key):
        k_reset, k_act = jax.random.split(key)
        states = vec.reset(jax.random.split(k_reset, 64))

        def body(states, k):
            states = vec.step(states, jax.random.randint(k, (64,), 0, 7))
            bad = ~jnp.all(jnp.isfinite(states.obs)) | ~jnp.all(jnp.isfinite(states.data.qpos))
            return states, (bad, states.terminated | states.truncated)

        return jax.lax.scan(body, states, jax.random.split(k_act, 1000))[1]

    bad, done = rollout(jax.random.key(0))
    assert not bool(jnp.any(bad))
    assert int(done.sum()) > 64  # episodes ended and were reset along the way


def test_step_compiles_once(worlds):
    vec, reset, _ = worlds
    counted = chex.assert_max_traces(n=1)(vec.step)
    step = jax.jit(counted)
    states = reset(jax.random.split(jax.random.key(0), 64))
    for i in range(3):
        states = step(states, jnp.full((64,), i % 7, jnp.int32))
    chex.clear_trace_counter()


def test_auto_reset_gives_new_forest_and_keeps_final_obs(worlds):
    _, reset, step = worlds
    states = reset(jax.random.split(jax.random.key(0), 64))
    states = states.replace(max_steps=jnp.full((64,), 5, jnp.int32).at[0].set(1))
    after = step(states, jnp.full((64,), HOVER, jnp.int32))
    assert bool(after.truncated[0]) and not bool(after.truncated[1])
    assert not np.allclose(after.forest.xy[0], states.forest.xy[0])
    np.testing.assert_array_equal(after.forest.xy[1], states.forest.xy[1])
    assert int(after.step_count[0]) == 0 and int(after.step_count[1]) == 1
    assert float(after.metrics["episode_length"][0]) == 1.0  # the episode that ended
    assert float(after.episode_return[0]) == 0.0
    assert float(after.metrics["episode_return"][0]) == pytest.approx(float(after.reward[0]))
    assert not np.allclose(after.final_obs[0], after.obs[0])
    np.testing.assert_array_equal(after.final_obs[1], after.obs[1])


def test_readme_snippet_steps_512_worlds():
    import sourceseek_jax as ss

    env = ss.SourceSeekEnv(ss.EnvConfig(num_envs=512))
    vec = ss.AutoResetVecEnv(env)
    states = jax.jit(vec.reset)(jax.random.split(jax.random.key(0), 512))
    states = jax.jit(vec.step)(states, jnp.zeros(512, jnp.int32))
    assert states.obs.shape == (512, env.observation_size)


@pytest.mark.parametrize(
    "field,value",
    [
        ("num_envs", 0),
        ("tree_radius_min_m", -0.1),
        ("num_trees", 10_000),
        ("goal_radius_m", 100.0),
        ("control_period_s", 0.03),
    ],
)
def test_bad_config_raises_naming_field(field, value):
    with pytest.raises(ValueError, match=field):
        EnvConfig(**{field: value})


def test_a_time_step_so_small_that_the_period_overflows_is_refused():
    # Found by the hypothesis test of the CLI: 0.2 / 5e-324 is inf, and round(inf) raised OverflowError.
    with pytest.raises(ValueError, match="control_period_s"):
        EnvConfig(physics_dt_s=5e-324)


def test_fast_and_plain_reset_paths_agree(env, worlds):
    few, reset, step_few = worlds  # resets up to 64 / 16 = 4 worlds a step the fast way
    every = AutoResetVecEnv(env, reset_budget=64)
    step_every = jax.jit(every.step)

    def rollout(step):
        states = reset(jax.random.split(jax.random.key(5), 64))
        states = states.replace(max_steps=jnp.arange(64, dtype=jnp.int32) % 7 + 1)
        done = []
        for k in jax.random.split(jax.random.key(6), 12):
            states = step(states, jax.random.randint(k, (64,), 0, 7))
            done.append(int(jnp.sum(states.terminated | states.truncated)))
        return states, np.array(done)

    (a, done_a), (b, _) = rollout(step_few), rollout(step_every)
    assert few.reset_budget == 4 and done_a.max() > 4 and done_a.min() <= 4  # both paths were taken
    chex.assert_trees_all_equal(jax.random.key_data(a.key), jax.random.key_data(b.key))
    chex.assert_trees_all_equal(a.replace(key=None), b.replace(key=None))


def test_world_mjcf_loads_in_mujoco(env, env_config, reset, tmp_path):
    import mujoco

    from sourceseek_jax.scene import write_world_mjcf

    state = reset(jax.random.key(2))
    path = write_world_mjcf(state, env_config.scene_path, tmp_path / "world.xml")
    model = mujoco.MjModel.from_xml_path(str(path))
    trunks = [model.geom(i).name for i in range(model.ngeom) if model.geom(i).name.startswith("trunk_")]
    assert len(trunks) == env_config.num_trees
    assert model.geom("source") is not None
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.qpos[:3], np.asarray(state.data.qpos[:3]), atol=1e-4)


def test_non_finite_physics_cuts_the_episode_off_and_is_counted(env, reset):
    state = reset(jax.random.key(4))
    broken = state.replace(data=state.data.replace(qvel=state.data.qvel.at[0].set(jnp.nan)))
    after = jax.jit(env.step)(broken, jnp.int32(0))
    assert bool(after.truncated) and not bool(after.terminated) and float(after.metrics["nonfinite"]) == 1.0
    assert float(after.metrics["collision"]) == 0.0 and float(after.reward) == 0.0
    assert bool(jnp.all(jnp.isfinite(after.obs)))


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


def test_clearance_hand_values():
    cfg = EnvConfig(arena_size_m=40.0, ceiling_m=8.0, drone_radius_m=0.25)
    trunk = make_forest([[3.0, 0.0]], 0.5, height=10.0)
    # 3 m to the centre, minus the trunk's and the drone's radius.
    assert float(clearance(jnp.array([0.0, 0.0, 4.0]), trunk, cfg)) == pytest.approx(2.25)
    # The ground is nearer: 1 m up, less the drone's radius.
    assert float(clearance(jnp.array([0.0, 0.0, 1.0]), trunk, cfg)) == pytest.approx(0.75)
    # A wall counts from the drone's centre (out_of_arena), the ceiling too.
    assert float(clearance(jnp.array([-19.6, 0.0, 4.0]), trunk, cfg)) == pytest.approx(0.4, abs=1e-5)
    assert float(clearance(jnp.array([0.0, 0.0, 7.9]), trunk, cfg)) == pytest.approx(0.1, abs=1e-5)
    # Touching the trunk is negative; a trunk below the drone or an inactive one does not count.
    assert float(clearance(jnp.array([2.5, 0.0, 4.0]), trunk, cfg)) == pytest.approx(-0.25)
    low = make_forest([[3.0, 0.0]], 0.5, height=2.0)
    assert float(clearance(jnp.array([2.5, 0.0, 4.0]), low, cfg)) == pytest.approx(3.75)
    gone = trunk.replace(active=jnp.zeros(1, bool))
    assert float(clearance(jnp.array([2.5, 0.0, 4.0]), gone, cfg)) == pytest.approx(3.75)
