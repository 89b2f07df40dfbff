"""config: every field's checks, and the presets."""

import pytest

from sourceseek_jax.config import EnvConfig, default_config, seed_config


@pytest.mark.parametrize(
    "field,value",
    [
        ("num_envs", 0),
        ("tree_radius_min_m", -0.1),
        ("num_trees", 10_000),
        ("goal_radius_m", 100.0),
        ("control_period_s", 0.03),
        ("belief_steering", True),  # without the onboard filter
        ("search_time_s", -1.0),
    ],
)
def test_bad_config_raises_naming_field(field, value):
    with pytest.raises(ValueError, match=field):
        EnvConfig(**{field: value})


@pytest.mark.parametrize(
    "field,value",
    [
        ("signal_noise_std", (0.1, 0.05)),  # min > max
        ("signal_noise_std", -0.01),
        ("los_attenuation", 0.0),
        ("los_attenuation", (0.6, 1.2)),
        ("source_speed_mps", (1.0, 2.0, 3.0)),
        ("source_speed_mps", "fast"),
    ],
)
def test_a_bad_range_is_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"^{field} must be a value or a range MIN,MAX with MIN <= MAX"):
        EnvConfig(**{field: value})


def test_a_single_value_pins_a_range_and_a_pair_is_kept():
    cfg = EnvConfig(signal_noise_std=0.1, los_attenuation=(0.6, 1), source_speed_mps=[0, 1.2])
    assert cfg.signal_noise_std == (0.1, 0.1)
    assert cfg.los_attenuation == (0.6, 1.0)
    assert cfg.source_speed_mps == (0.0, 1.2)


def test_a_time_step_so_small_that_the_period_overflows_is_refused():
    # Found by the hypothesis test of the CLI: 0.2 / 5e-324 is inf, and round(inf) raised OverflowError.
    with pytest.raises(ValueError, match="control_period_s"):
        EnvConfig(physics_dt_s=5e-324)


def test_the_longest_horizon_by_hand_and_the_default_cap_keeps_it():
    # 40 m arena, no search time: spawn corners 36 m apart each way, 1 m of height between start and
    # source: d0 = sqrt(36^2 + 36^2 + 1) = 50.922 m; N = ceil(3 * 50.922 / 0.4) = ceil(381.9) = 382.
    assert EnvConfig().longest_horizon_steps == 382
    # The default task: 100 m arena (96 m each way), 20 s of search at 2 m/s:
    # N = ceil((3 * 135.768 + 40) / 0.4) = ceil(1118.3) = 1119, under the preset's cap, so no world's
    # horizon is cut short of three times its straight flight.
    env = default_config().env
    assert env.longest_horizon_steps == 1119
    assert env.max_episode_steps >= env.longest_horizon_steps
    # The report's setup keeps its cap (500), which its 40 m arena never reaches.
    assert seed_config().env.max_episode_steps == 500 > seed_config().env.longest_horizon_steps


def test_seed_preset_matches_the_report():
    t = seed_config().train
    assert (t.eps_max, t.eps_min, t.eps_stop_decay) == (0.9, 0.3, 10000.0)
    assert (t.learning_rate, t.lr_decay, t.lr_decay_epochs, t.epochs) == (1e-3, 0.1, 70, 300)
    assert t.target_update_period == 10
    e = seed_config().env
    assert (e.reward_distance_factor, e.signal_gain, e.goal_reward, e.collision_reward) == (0.001, 0.1, 1000.0, -100.0)


def test_a_target_success_without_validation_is_refused_naming_the_field():
    from sourceseek_jax.config import Config, TrainConfig

    with pytest.raises(ValueError, match="^target_success must be 0 without validation"):
        Config(train=TrainConfig(target_success=0.9, eval_every_epochs=0))
    with pytest.raises(ValueError, match="^target_success must be in"):
        TrainConfig(target_success=1.5)
    assert Config(train=TrainConfig(target_success=0.9, eval_every_epochs=5)).train.target_success == 0.9


def test_the_configs_come_in_parts_and_keep_their_flat_field_names(tmp_path):
    import dataclasses
    import json

    from sourceseek_jax import runs
    from sourceseek_jax.config import ENV_PARTS, TRAIN_PARTS, Config, TrainConfig

    for cls, parts in ((EnvConfig, ENV_PARTS), (TrainConfig, TRAIN_PARTS)):
        assert all(issubclass(cls, part) for part in parts)
        in_parts = [f.name for part in parts for f in dataclasses.fields(part)]
        assert in_parts == [f.name for f in dataclasses.fields(cls)]  # every field in one part, in their order
    assert [p.PART for p in ENV_PARTS] == ["world", "forest", "sensor", "observation", "reward"]
    # config.json holds each section's fields by their flat names, and a file in another order loads.
    data = runs.config_to_dict(default_config())
    assert "num_trees" in data["env"] and "memory_size" in data["train"] and "PART" not in data["env"]
    shuffled = {section: dict(reversed(list(values.items()))) for section, values in data.items()}
    assert runs.config_from_dict(json.loads(json.dumps(shuffled))) == default_config()
    with pytest.raises(ValueError, match="unknown config field 'PART'"):
        runs.config_from_dict({"env": {"PART": "world"}, "train": {}})
    assert Config().env.forest_capacity > 0  # a part's derived quantity, read through the whole config
