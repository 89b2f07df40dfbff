"""evaluate (the command): the table and eval.json, splits, seeds, sweeps and bad input."""

import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from .conftest import the_error_line


def test_eval_json_schema(tiny_run, tmp_path, capsys):
    from sourceseek_jax import evaluate

    shutil.copytree(tiny_run, tmp_path / "r")  # evaluate writes into the run directory
    argv = ["--run", str(tmp_path / "r"), "--episodes", "20", "--num-trees", "5", "--split", "test", "--no-progress"]
    assert evaluate.main(argv) == 0
    printed = capsys.readouterr()
    assert "found within" in printed.out and "paired with agent on the same 20 worlds" in printed.out
    assert "flying" not in printed.err  # --no-progress: no bar
    report = json.loads((tmp_path / "r" / "eval.json").read_text())
    assert report["schema_version"] == 3 and report["episodes"] == 20
    assert report["split"] == "test" and report["num_seeds"] == 1
    # The agent the run stands for: its best validation's checkpoint (the first of equals), not its newest.
    validated = [r for r in map(json.loads, (tmp_path / "r" / "metrics.jsonl").read_text().splitlines())
                 if "val_success_rate" in r]  # fmt: skip
    best_epoch = max(validated, key=lambda r: float(np.mean(r["val_success_rate"])))["epoch"]
    assert report["checkpoint"] == "best" and report["checkpoint_epoch"] == best_epoch
    assert report["env_overrides"] == {"num_trees": 5}
    # The greedy action is the network's argmax, and evaluate says so.
    assert report["agent_choice"] == "the Q-network's argmax alone"
    assert "the agent chooses by the Q-network's argmax alone\n" in printed.out
    searchers = {"random", "chemotaxis", "chemotaxis_avoid", "gradient", "ranging", "particle_filter", "oracle"}
    assert set(report["policies"]) == {"agent"} | searchers
    for row in report["policies"].values():
        for key in (
            "success_rate",
            "collision_rate",
            "timeout_rate",
            "success_rate_ci95",
            "mean_steps_to_source",
            "median_steps_to_source",
            "path_efficiency",
            "collisions_by_cause",
        ):
            assert key in row
        assert row["success_rate"] + row["collision_rate"] + row["timeout_rate"] == pytest.approx(1.0)
        # Every world's record, in world order, so that anyone can pair policies.
        worlds = row["per_world"]
        assert len(worlds["outcome"]) == len(worlds["steps"]) == len(worlds["start_distance_m"]) == 20
        assert worlds["outcome"].count("found") / 20 == pytest.approx(row["success_rate"])
        assert worlds["outcome"].count("crashed") / 20 == pytest.approx(row["collision_rate"])
        # Where each search ended, and the world it was: a found world ended within the goal radius.
        for outcome, distance in zip(worlds["outcome"], worlds["final_distance_m"], strict=True):
            assert distance >= 0 and (outcome != "found" or distance < 2.0)
        for outcome, steps, cap in zip(worlds["outcome"], worlds["steps"], worlds["cap"], strict=True):
            assert steps == cap if outcome == "timed_out" else steps <= cap
        assert len(worlds["conditions/arena_size_m"]) == 20
    for name in ("particle_filter", "random"):
        near = report["policies"][name]["per_world"]["belief_near_person"]
        assert all(0 <= v <= 1 + 1e-5 for v in near) if name == "particle_filter" else near == [None] * 20, (name, near)
        assert len(row["found_by"]["found_share"]) == len(evaluate.DEADLINES_S)
        assert row["found_by"]["found_share"][-1] <= row["success_rate"]
    # The same worlds for every policy: the same start distances.
    distances = {tuple(r["per_world"]["start_distance_m"]) for r in report["policies"].values()}
    assert len(distances) == 1
    paired = report["paired"]["agent"]
    assert set(paired) == searchers
    oracle = paired["oracle"]
    found = {n: np.array(report["policies"][n]["per_world"]["outcome"]) == "found" for n in ("agent", "oracle")}
    assert oracle["success_difference"]["difference"] == pytest.approx(found["oracle"].mean() - found["agent"].mean())
    assert oracle["step_ratio"]["worlds"] == int(np.sum(found["oracle"] & found["agent"]))
    assert evaluate.main(["--run", str(tmp_path / "missing")]) == 2


def test_a_checkpoint_of_another_layout_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    from sourceseek_jax import evaluate, runs
    from sourceseek_jax.checkpoint import Checkpointer, CheckpointError

    # Written with two leaves, read back as three (a state that gained a field).
    ckpt = Checkpointer(tmp_path / "r", keep=1)
    ckpt.save(1, {"a": jnp.zeros(3), "b": jnp.ones(2)})
    with pytest.raises(CheckpointError) as err:
        ckpt.restore(lambda key: {"a": jnp.zeros(3), "b": jnp.ones(2), "c": jnp.ones(4)}, jax.random.key(0))
    ckpt.close()
    message = str(err.value)
    assert "another layout" in message and "\n" not in message and len(message) < 400, message
    # evaluate turns it into one line and exit 2, writing nothing.
    (tmp_path / "r" / "checkpoints").mkdir(exist_ok=True)

    def refuse(run_dir, *args, **kwargs):
        raise CheckpointError(message)

    monkeypatch.setattr(runs, "load_run", refuse)
    capsys.readouterr()  # the restore's own warning above
    assert evaluate.main(["--run", str(tmp_path / "r"), "--policies", "agent"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("evaluate: error: checkpoint "), lines
    assert not (tmp_path / "r" / "eval.json").exists()


@pytest.fixture(scope="module")
def two_seed_run(tmp_path_factory):
    """A run directory of two seeds at their initial parameters, for the per-seed reports.

    What is reported per seed does not depend on training, so the checkpoint
    is the state ``Trainer.init`` makes (each seed its own parameters):
    compiling one training epoch would cost more than every test that uses it.
    """
    from sourceseek_jax import runs
    from sourceseek_jax.agents.dqn.train import make_train
    from sourceseek_jax.checkpoint import Checkpointer

    from .conftest import tiny_config

    run_dir = tmp_path_factory.mktemp("seeds") / "s"
    run_dir.mkdir()
    config = tiny_config(num_seeds=2, epochs=1)
    runs.write_config(run_dir, config)
    trainer = make_train(config)
    checkpointer = Checkpointer(run_dir, keep=1)
    checkpointer.save(1, jax.jit(trainer.init)(trainer.root_key()))
    checkpointer.close()
    return run_dir


def test_a_multi_seed_run_is_reported_per_seed_and_over_seeds(two_seed_run, capsys):
    from sourceseek_jax import evaluate

    argv = ["--run", str(two_seed_run), "--split", "test", "--episodes", "12", "--policies", "agent,oracle"]
    assert evaluate.main(argv) == 0
    printed = capsys.readouterr().out
    report = json.loads((two_seed_run / "eval.json").read_text())
    assert report["split"] == "test" and report["num_seeds"] == 2
    assert list(report["policies"]) == ["agent/seed0", "agent/seed1", "oracle"]
    spread = report["agent_over_seeds"]
    rates = [report["policies"][f"agent/seed{i}"]["success_rate"] for i in (0, 1)]
    assert spread["success_rate"]["per_seed"] == rates
    assert spread["success_rate"]["mean"] == pytest.approx(np.mean(rates))
    assert spread["success_rate"]["std"] == pytest.approx(np.std(rates, ddof=1))
    for name in ("agent/seed0", "agent/seed1", "oracle", "agent over 2 seeds"):
        assert name in printed


def test_a_sweep_writes_a_table_and_a_plot_for_every_value(two_seed_run, tmp_path, capsys, monkeypatch):
    from sourceseek_jax import evaluate, heldout, runs

    built = []  # the (world, task) of every env the sweep flies

    class Spy(heldout.SourceSeekEnv):
        def __init__(self, config, task=None):
            built.append((config, task))
            super().__init__(config, task)

    monkeypatch.setattr(heldout, "SourceSeekEnv", Spy)
    # 12 episodes as the multi-seed test flies: the sweep's first value (1.0) is the run's own, so that program is
    # the one the compilation cache has from there.
    argv = ["--run", str(two_seed_run), "--sweep", "occlusion", "--episodes", "12", "--policies", "agent,oracle"]
    before = sorted(p.name for p in two_seed_run.iterdir())
    assert evaluate.main([*argv, "--out", str(tmp_path / "occlusion.json")]) == 0
    assert sorted(p.name for p in two_seed_run.iterdir()) == before  # --out: nothing written into the run
    # The worlds move; the drone is built for the run's task and is not told the value.
    task = runs.load_run_config(two_seed_run).env
    assert [w.los_attenuation for w, _ in built] == [(v, v) for v in (1.0, 0.8, 0.6)]
    assert all(t == task for _, t in built)
    printed = capsys.readouterr().out
    sweep = json.loads((tmp_path / "occlusion.json").read_text())
    assert sweep["field"] == "los_attenuation" and sweep["values"] == [1.0, 0.8, 0.6]
    assert sweep["split"] == "val"
    assert set(sweep["success_rate"]) == {"agent", "oracle"} and len(sweep["success_rate"]["oracle"]) == 3
    per_seed = sweep["agent_per_seed"]
    for v in range(3):  # the agent's row is its mean over the seeds
        mean = np.mean([per_seed[f"agent/seed{i}"]["success_rate"][v] for i in (0, 1)])
        assert sweep["success_rate"]["agent"][v] == pytest.approx(mean)
    assert (tmp_path / "occlusion.png").stat().st_size > 1000  # beside the report
    assert "success_rate against los_attenuation" in printed


def test_out_puts_the_report_elsewhere_and_leaves_the_runs_own(two_seed_run, tmp_path):
    from sourceseek_jax import evaluate

    run = tmp_path / "r"
    shutil.copytree(two_seed_run, run)
    own = '{"the run": "its own report"}\n'
    (run / "eval.json").write_text(own)
    before = sorted(p.name for p in run.iterdir())
    # The flight of the multi-seed test above (its programs are in the compilation cache), reported elsewhere.
    report = tmp_path / "report.json"
    argv = ["--run", str(run), "--split", "test", "--episodes", "12", "--policies", "agent,oracle"]
    assert evaluate.main([*argv, "--out", str(report)]) == 0
    assert list(json.loads(report.read_text())["policies"]) == ["agent/seed0", "agent/seed1", "oracle"]
    assert (run / "eval.json").read_text() == own
    assert sorted(p.name for p in run.iterdir()) == before  # nothing written into the run


@pytest.mark.parametrize(
    "extra,needle",
    [
        (["--split", "train"], "--split"),
        (["--sweep", "wind"], "--sweep"),
        (["--episodes", "0"], "--episodes"),
        (["--policies", "agent,telepathy"], "unknown policy telepathy"),
        (["--policies", "agent,infotaxis"], "infotaxis does not fly on this run's worlds (sensor range"),
        (["--sweep", "noise", "--signal-noise-std", "0.1"], "--signal-noise-std"),
        (["--sweep", "trees", "--arena-size-m", "20"], "--sweep trees"),
        (["--checkpoint", "newest"], "--checkpoint"),
        (["--out", "report.txt"], "--out report.txt: must be a .json"),
        (["--out", "no/such/dir/report.json"], "--out no/such/dir/report.json: no directory"),
        (["--policies", "no_such_module_here:make"], "--policies no_such_module_here:make: cannot import"),
        (["--policies", "tests.test_evaluate:missing"], "tests.test_evaluate has no function missing"),
        (["--policies", "tests.test_evaluate:"], "a policy of your own is MODULE:FACTORY"),
        (["--policies", "tests.test_evaluate:not_a_policy"], "returned int, not a policy with init(key)"),
    ],
)
def test_bad_evaluate_input_is_one_line_and_exit_2(tiny_run, extra, needle, capsys):
    from sourceseek_jax import evaluate

    before = sorted(p.name for p in tiny_run.iterdir())
    assert evaluate.main(["--run", str(tiny_run), *extra]) == 2
    assert needle in the_error_line(capsys, "evaluate")
    assert sorted(p.name for p in tiny_run.iterdir()) == before  # nothing written


def straight_ahead(config):
    """A policy of a user's own, as ``--policies tests.test_evaluate:straight_ahead`` builds it: +x, always."""
    from sourceseek_jax.agents.policy import memoryless

    return memoryless(lambda obs, key: jnp.int32(0))


def toward_the_filter_estimate(config, task):
    """One that asks for the task too: the particle filter searcher, flown under another name."""
    from sourceseek_jax.agents.baselines import particle_filter_policy

    return particle_filter_policy(config, task=task)


def not_a_policy(config):
    return 3


def test_a_policy_of_ones_own_flies_paired_on_the_same_worlds_and_from_python_too(tiny_run, tmp_path, capsys):
    from sourceseek_jax import evaluate, runs
    from sourceseek_jax.agents.baselines import particle_filter_policy

    own = ["tests.test_evaluate:straight_ahead", "tests.test_evaluate:toward_the_filter_estimate"]
    out = tmp_path / "own.json"
    argv = ["--run", str(tiny_run), "--episodes", "8", "--policies", ",".join(["particle_filter", *own])]
    assert evaluate.main([*argv, "--no-progress", "--out", str(out)]) == 0
    assert f"paired with {own[0]} on the same 8 worlds" in capsys.readouterr().out
    report = json.loads(out.read_text())
    assert list(report["policies"]) == ["particle_filter", *own]
    assert set(report["paired"]) == set(own)  # each policy of one's own is paired with every other
    assert set(report["paired"][own[0]]) == {"particle_filter", own[1]}
    # Built with the task, the filter under another name flies as the filter does.
    assert report["policies"][own[1]]["per_world"] == report["policies"]["particle_filter"]["per_world"]
    # From Python: the same worlds, the same records (the command's program, so the compilation cache's).
    task = runs.load_run_config(tiny_run).env
    policies = {
        "particle_filter": particle_filter_policy(task),
        own[0]: straight_ahead(task),
        own[1]: toward_the_filter_estimate(task, task),
    }
    compared = evaluate.compare(task, policies, episodes=8, split="val")
    for name in policies:
        assert compared["policies"][name]["per_world"] == report["policies"][name]["per_world"]
        assert compared["policies"][name]["found_by"] == report["policies"][name]["found_by"]
    assert list(compared["paired"]) == ["particle_filter"]  # the first, by default
    from_python = compared["paired"]["particle_filter"][own[0]]["success_difference"]["difference"]
    from_the_command = report["paired"][own[0]]["particle_filter"]["success_difference"]["difference"]
    assert from_python == pytest.approx(-from_the_command)  # the same pair, the other way round


def test_a_policy_of_ones_own_keeps_what_it_says_it_believes():
    # render draws a policy's belief through its ``believes``; a MODULE:FACTORY policy keeps it.
    from sourceseek_jax import run_command
    from sourceseek_jax.agents.baselines import particle_belief
    from sourceseek_jax.config import EnvConfig

    own = lambda name: run_command.custom_policy(f"tests.test_evaluate:{name}", EnvConfig(num_trees=0))  # noqa: E731
    assert own("toward_the_filter_estimate").believes is particle_belief
    assert own("straight_ahead").believes is None


def test_a_run_without_checkpoints_is_one_line_and_exit_2(tmp_path, capsys):
    from sourceseek_jax import evaluate

    (tmp_path / "r").mkdir()
    assert evaluate.main(["--run", str(tmp_path / "r")]) == 2
    assert "no checkpoints" in the_error_line(capsys, "evaluate")


def test_best_of_a_run_that_never_validated_is_one_line_and_exit_2(tiny_run, tmp_path, capsys):
    from sourceseek_jax import evaluate

    shutil.copytree(tiny_run, tmp_path / "r", ignore=shutil.ignore_patterns("best"))
    assert evaluate.main(["--run", str(tmp_path / "r"), "--checkpoint", "best"]) == 2
    assert "--checkpoint best" in the_error_line(capsys, "evaluate")
    assert not (tmp_path / "r" / "best").exists() and not (tmp_path / "r" / "eval.json").exists()
    # Asked for none, such a run flies its newest.
    argv = ["--run", str(tmp_path / "r"), "--episodes", "20", "--num-trees", "5", "--split", "test", "--no-progress"]
    assert evaluate.main([*argv, "--policies", "agent"]) == 0
    report = json.loads((tmp_path / "r" / "eval.json").read_text())
    assert report["checkpoint"] == "latest" and report["checkpoint_epoch"] == 4


def test_the_hardest_corner_is_every_range_at_its_hard_end():
    from sourceseek_jax import evaluate, run_command
    from sourceseek_jax.config import default_config

    task = default_config().env
    assert run_command.hardest_corner(task) == {
        "signal_noise_std": 0.15,
        "los_attenuation": 0.6,
        "source_speed_mps": 1.2,
        "arena_size_m": 100.0,
    }
    args = evaluate.build_parser().parse_args(["--run", "r", "--worlds", "hardest", "--signal-noise-std", "0.1"])
    worlds, overrides = run_command.pinned_worlds(task, run_command.requested_worlds(args, task))
    assert worlds.signal_noise_std == (0.1, 0.1)  # a flag given too wins
    assert worlds.los_attenuation == (0.6, 0.6) and worlds.arena_size_m == (100.0, 100.0)
    assert worlds.num_trees == task.num_trees  # the largest arena keeps every trunk


def test_a_pinned_arena_keeps_the_runs_trunk_density():
    from sourceseek_jax import evaluate, run_command
    from sourceseek_jax.config import EnvConfig

    task = EnvConfig(arena_size_m=(30.0, 100.0), num_trees=120)  # 120 trunks stand in the 100 m arena
    worlds, overrides = run_command.pinned_worlds(task, {"arena_size_m": (40.0, 40.0)})
    assert worlds.arena_size_m == (40.0, 40.0) and worlds.num_trees == 19  # 120 * 0.4^2 = 19.2
    assert overrides == {"arena_size_m": (40.0, 40.0), "num_trees": 19}  # what eval.json reports
    assert run_command.pinned_worlds(task, {"arena_size_m": (50.0, 60.0)})[0].num_trees == 43  # by the largest
    assert run_command.pinned_worlds(task, {"arena_size_m": (40.0, 40.0), "num_trees": 5})[0].num_trees == 5  # given
    assert run_command.pinned_worlds(task, {"signal_noise_std": (0.1, 0.1)})[0].num_trees == 120
    # A larger arena than the run's spreads its trunks: the default task's 40 over 100 m.
    assert run_command.pinned_worlds(EnvConfig(), {"arena_size_m": (100.0, 100.0)})[0].num_trees == 40
    # The sweep pins each of its values the same way.
    assert [evaluate._replaced(task, {"arena_size_m": v}, "arena").num_trees for v in (40.0, 60.0, 100.0)] == [
        19,
        43,
        120,
    ]
