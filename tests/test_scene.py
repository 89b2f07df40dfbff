"""scene: a world written as MJCF loads in MuJoCo."""

import jax
import numpy as np

# Not float_sensitive: the file holds the state's own numbers, whatever the instruction set made them.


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
