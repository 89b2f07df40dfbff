"""Time to solve: wall time from ``python train.py`` to an agent that finds the person, ours and SB3's.

Reproduce: ``pip install -e '.[bench]' && python benchmarks/time_to_solve.py [--out docs]``.

What a user feels is not env steps per second but how long it takes from
starting a run to a greedy agent that succeeds.  In one run on this machine,
each in a fresh process timed from its start (imports and compiling
included), each within its own wall budget:

* **ours**: ``train.py --preset default`` with a validation every
  ``--eval-every`` epochs (the preset's own schedule is too sparse to time a
  threshold), with an empty compilation cache of its own (the time of a
  first run: ``train.py`` otherwise reads back what an earlier run compiled), and
* **SB3**: Stable-Baselines3's DQN (PyTorch, CPU) through ``sourceseek_jax.sb3``'s
  512-world vector env: an MLP of our dense widths, batch 512, the replay
  size, discount, n-step return, epsilon schedule (in env steps), soft
  target factor, gradient clip and Huber loss of our learner, and the
  task's rewards scaled as our learner scales them (not its shaping terms,
  which need the source's distance); learning rate, train frequency and
  target interval are flags (defaults: ours, one update per vector step).
  SB3's DQN has no double-Q target.

Both are validated the same way: the greedy policy on the first
``eval_episodes`` worlds of the ``val`` split (``heldout.rollout``; SB3's
network is flown as a JAX function of its weights), every ``--eval-every``
epochs of env steps (an epoch of the preset: 100 x 512).  Validation time
counts in the wall time of both (the JSON line also gives the time to 95%
less it).  Prints the command, the machine, a table, a JSON line and the
verdicts; writes ``time_to_solve.png`` (success against wall time) and
``time_to_solve.json`` (both curves and the JSON line) to ``--out``.
"Not reached" within a budget is an answer: SB3 then counts as more than
budget / ours times slower, which the verdict says.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import shlex
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
THRESHOLDS = (0.95, 0.99)
#: SB3's settings unless flags replace them (``run_sb3`` reads them by these names): the ideal task's sweep's.
SB3_SETTINGS = {"sb3_lr": 5e-4, "sb3_train_freq": 1, "sb3_target_interval": 10, "sb3_reward_scale": 0.01}
#: Done-when figures of the time-to-solve issue.
TARGETS = {"ours_to_95_s": 60.0, "ours_run_s": 180.0, "compile_s": 15.0, "vs_sb3": 10.0}


def first_reach(curve: list[dict], threshold: float, field: str = "t_s") -> float | None:
    """``field`` (wall time) of the first validation whose success is at least ``threshold``; None if none.

    ``field="less_validation"``: that wall time less the time spent validating until then.
    """
    point = next((p for p in curve if p["success"] >= threshold), None)
    if point is None:
        return None
    return round(point["t_s"] - point["val_s"], 2) if field == "less_validation" else point[field]


def _mean(x) -> float:
    values = x if isinstance(x, list) else [x]
    return sum(values) / len(values)


def run_ours(args, workdir: str) -> dict:
    """``train.py`` in a fresh process; its validation curve against wall time since the launch."""
    cmd = [
        sys.executable, os.path.join(ROOT, "train.py"), "--preset", args.preset, "--runs-dir", workdir, "--run-name",
        "ours", "--no-progress", "--eval-every-epochs", str(args.eval_every), *shlex.split(args.ours_args),
    ]  # fmt: skip
    # A cold compilation cache of its own: the time to solve of a first run, whatever earlier runs compiled.
    cold = {**os.environ, "JAX_COMPILATION_CACHE_DIR": os.path.join(workdir, "xla-cache")}
    launch = time.time()
    out, finished = _run(cmd, args.ours_budget_s, env=cold)
    run_s = time.time() - launch
    from pathlib import Path

    from sourceseek_jax.training import read_metrics

    rows = read_metrics(Path(workdir, "ours", "metrics.jsonl"))
    curve, val_s = [], 0.0
    for r in rows:
        val_s += r.get("val_time_s", 0.0)
        if "val_success_rate" in r:
            curve.append({
                "t_s": round(r["unix_time_s"] - launch, 2),
                "val_s": round(val_s, 2),
                "env_steps": r["env_steps"],
                "success": _mean(r["val_success_rate"]),
                "collision": _mean(r["val_collision_rate"]),
            })  # fmt: skip
    compiled = re.search(r"compiled one epoch in ([\d.]+) s", out)
    rates = sorted(r["env_steps_per_s"] for r in rows)
    return {
        "command": "python " + " ".join(shlex.quote(c) for c in [os.path.relpath(cmd[1], ROOT), *cmd[2:]]),
        "curve": curve,
        "run_s": round(run_s, 1),
        "finished": finished,
        "compile_s": float(compiled.group(1)) if compiled else None,
        "val_s": round(val_s, 1),
        "env_steps_per_s": rates[len(rates) // 2] if rates else None,
        "env_steps": rows[-1]["env_steps"] if rows else 0,
    }


def run_sb3(args, workdir: str) -> dict:
    """SB3 in a fresh process (this script's ``--sb3-worker``); its curve against wall time since the launch."""
    path = os.path.join(workdir, "sb3.jsonl")
    flags = ["--sb3-lr", str(args.sb3_lr), "--sb3-train-freq", str(args.sb3_train_freq)]
    flags += ["--sb3-target-interval", str(args.sb3_target_interval), "--sb3-reward-scale", str(args.sb3_reward_scale)]
    flags += ["--preset", args.preset, "--eval-every", str(args.eval_every), "--seed", str(args.seed)]
    launch = time.time()
    cmd = [sys.executable, os.path.abspath(__file__), "--sb3-worker", path, "--sb3-launch", repr(launch), *flags]
    _, finished = _run(cmd, args.sb3_budget_s)
    run_s = time.time() - launch
    curve = [json.loads(line) for line in open(path)] if os.path.exists(path) else []
    return {"settings": " ".join(flags[:8]), "curve": curve, "run_s": round(run_s, 1), "finished": finished,
            "env_steps": curve[-1]["env_steps"] if curve else 0}  # fmt: skip


class WorkerFailed(SystemExit):
    """A worker process exited with an error: the benchmark ends with its message unless its caller goes on."""


def _run(cmd: list[str], budget_s: float, env: dict | None = None) -> tuple[str, bool]:
    """(stdout and stderr, whether it ended by itself within ``budget_s``); a failure raises ``WorkerFailed``."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT, env=env)
    try:
        out, _ = proc.communicate(timeout=budget_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        return out, False
    if proc.returncode != 0:
        raise WorkerFailed(f"time_to_solve: {' '.join(cmd[:3])} ... exited {proc.returncode}:\n{out[-3000:]}")
    return out, True


def sb3_worker(args) -> None:
    """Trains SB3 DQN until killed, appending a validation line to ``args.sb3_worker`` every ``eval_every`` epochs."""
    import jax
    import jax.numpy as jnp
    import torch
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback

    from sourceseek_jax.agents.policy import memoryless
    from sourceseek_jax.config import PRESETS
    from sourceseek_jax.env import SourceSeekEnv
    from sourceseek_jax.heldout import eval_keys, rollout
    from sourceseek_jax.hostdevices import cpu_cores
    from sourceseek_jax.sb3 import make_vec_env

    torch.set_num_threads(cpu_cores())
    config = PRESETS[args.preset]()
    cfg = config.train
    num_envs = config.env.num_envs
    overrides = {k: v for k, v in dataclasses.asdict(config.env).items() if k != "num_envs"}
    keys = eval_keys("val", 0, cfg.eval_episodes)
    env = SourceSeekEnv(config.env)

    @jax.jit
    def rates(layers):
        def act(obs, key):
            x = obs
            for i, (w, b) in enumerate(layers):
                x = x @ w + b
                x = jax.nn.relu(x) if i < len(layers) - 1 else x
            return jnp.argmax(x).astype(jnp.int32)

        outcome = rollout(env, memoryless(act), keys)["outcome"]
        return jnp.mean(outcome == 0), jnp.mean(outcome == 1)

    total = 10**9  # SB3 trains until this process is killed at its budget
    model = DQN(
        "MlpPolicy",
        make_vec_env(num_envs, reward_scale=args.sb3_reward_scale, **overrides),
        learning_rate=args.sb3_lr,
        buffer_size=cfg.replay_capacity,
        learning_starts=cfg.learning_starts * num_envs,
        batch_size=cfg.batch_size,
        gamma=cfg.gamma,
        n_steps=cfg.n_step,
        train_freq=args.sb3_train_freq,  # vector steps of num_envs env steps
        gradient_steps=1,
        target_update_interval=args.sb3_target_interval * num_envs,  # SB3 counts env steps
        tau=cfg.target_tau,
        # Ours decays linearly by 1 / eps_stop_decay per iteration (num_envs env steps) down to eps_min.
        exploration_fraction=(cfg.eps_max - cfg.eps_min) * cfg.eps_stop_decay * num_envs / total,
        exploration_initial_eps=cfg.eps_max,
        exploration_final_eps=cfg.eps_min,
        max_grad_norm=cfg.max_grad_norm,
        policy_kwargs={"net_arch": list(cfg.hidden)},
        seed=args.seed,
        device="cpu",
    )
    every = args.eval_every * cfg.iterations_per_epoch * num_envs
    out = open(args.sb3_worker, "a")

    class Validate(BaseCallback):
        def __init__(self):
            super().__init__()
            self.next = every
            self.val_s = 0.0  # spent validating so far

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next:
                self.next += every
                linear = [m for m in self.model.q_net.q_net if isinstance(m, torch.nn.Linear)]
                layers = [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy()) for m in linear]
                t0 = time.time()
                success, collision = (float(x) for x in jax.device_get(rates(layers)))
                self.val_s += time.time() - t0
                t = time.time() - args.sb3_launch
                line = {"t_s": round(t, 2), "val_s": round(self.val_s, 2), "env_steps": int(self.num_timesteps),
                        "success": success, "collision": collision}  # fmt: skip
                out.write(json.dumps(line) + "\n")
                out.flush()
            return True

    model.learn(total_timesteps=total, callback=Validate())


def plot_curves(runs, path: str, thresholds=THRESHOLDS, size=(7, 4), ms=3.0, lw=1.3, legend_size=None) -> None:
    """Validation success against wall time, one line per ``(label, result or None, style)`` of ``runs``
    with a curve, and a dotted line at each of ``thresholds``; saved to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=size, dpi=110)
    for label, result, style in runs:
        if result and result["curve"]:
            t = [p["t_s"] for p in result["curve"]]
            ax.plot(t, [p["success"] for p in result["curve"]], style, ms=ms, lw=lw, label=label)
    for threshold in thresholds:
        ax.axhline(threshold, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("wall time since the process started, s (compile and validation included)")
    ax.set_ylabel("greedy success on validation worlds")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=legend_size)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _fmt(t: float | None) -> str:
    return "not reached" if t is None else f"{t:.1f} s"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="default", help="train.py preset for both learners' task")
    parser.add_argument("--eval-every", type=int, default=2, help="epochs (of 100 x 512 env steps) between validations")
    parser.add_argument("--ours-args", default="", help="extra train.py flags, e.g. '--target-success 0.99'")
    parser.add_argument("--ours-budget-s", type=float, default=600.0, help="wall budget of our run; 0 skips ours")
    parser.add_argument("--sb3-budget-s", type=float, default=1200.0, help="wall budget of SB3's run; 0 skips SB3")
    sb3 = SB3_SETTINGS
    parser.add_argument("--sb3-lr", type=float, default=sb3["sb3_lr"], help="SB3 learning rate")
    parser.add_argument("--sb3-train-freq", type=int, default=sb3["sb3_train_freq"],
                        help="SB3 vector steps (of 512 worlds) per update")  # fmt: skip
    parser.add_argument("--sb3-target-interval", type=int, default=sb3["sb3_target_interval"],
                        help="SB3 vector steps between target copies")  # fmt: skip
    parser.add_argument("--sb3-reward-scale", type=float, default=sb3["sb3_reward_scale"],
                        help="factor on the reward SB3 learns from")  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="SB3's seed")
    parser.add_argument("--out", default=".", help="folder of time_to_solve.png")
    parser.add_argument("--sb3-worker", help=argparse.SUPPRESS)
    parser.add_argument("--sb3-launch", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.sb3_worker:
        return sb3_worker(args)

    from _common import command_line, machine_line

    with tempfile.TemporaryDirectory() as workdir:
        ours = run_ours(args, workdir) if args.ours_budget_s > 0 else None
        sb3 = run_sb3(args, workdir) if args.sb3_budget_s > 0 else None
    learners = [(k, r) for k, r in (("ours", ours), ("sb3", sb3)) if r is not None]
    result = {"benchmark": "time_to_solve", "preset": args.preset}
    for key, r in learners:
        curve = r["curve"]
        result |= {f"{key}_to_{round(100 * h)}_s": first_reach(curve, h) for h in THRESHOLDS}
        result |= {
            f"{key}_to_95_less_validation_s": first_reach(curve, 0.95, "less_validation"),
            f"{key}_to_95_env_steps": first_reach(curve, 0.95, "env_steps"),
            f"{key}_final_success": curve[-1]["success"] if curve else None,
            f"{key}_last5_success": _mean([p["success"] for p in curve[-5:]]) if curve else None,
            f"{key}_env_steps": r["env_steps"],
            f"{key}_budget_s": getattr(args, f"{key}_budget_s"),
        }
    if ours is not None:
        result |= {
            "ours_run_s": ours["run_s"] if ours["finished"] else None,
            "ours_compile_s": ours["compile_s"],
            "ours_val_s": ours["val_s"],
            "ours_env_steps_per_s": ours["env_steps_per_s"],
        }
    if sb3 is not None:
        result["sb3_settings"] = sb3["settings"]
    os.makedirs(args.out, exist_ok=True)
    runs = [("sourceseek_jax (ours)", ours, "o-"), ("SB3 DQN", sb3, "s-")]
    plot_curves(runs, os.path.join(args.out, "time_to_solve.png"))
    with open(os.path.join(args.out, "time_to_solve.json"), "w") as f:
        json.dump({"result": result, "ours": ours, "sb3": sb3}, f)

    print(machine_line())
    print(command_line())
    if ours is not None:
        print(f"ours: {ours['command']}")
    print(f"{'learner':<26}{'to 95%':>14}{'to 99%':>14}{'final':>8}{'env steps':>12}{'wall':>10}")
    names = {"ours": "sourceseek_jax (ours)", "sb3": "SB3 DQN"}
    for key, r in learners:
        final = f"{r['curve'][-1]['success']:.3f}" if r["curve"] else "-"
        wall = f"{r['run_s']:.0f} s" + ("" if r["finished"] else "*")
        row = f"{names[key]:<26}{_fmt(result[f'{key}_to_95_s']):>14}{_fmt(result[f'{key}_to_99_s']):>14}{final:>8}"
        print(f"{row}{r['env_steps']:>12,}{wall:>10}")
    if not all(r["finished"] for _, r in learners):
        print("(* stopped at its wall budget)")
    print(json.dumps(result))
    if ours is not None:
        _verdicts(result, sb3 is not None, whole_run=not shlex.split(args.ours_args))


def _verdicts(result: dict, with_sb3: bool, whole_run: bool = True) -> None:
    """Prints each target's verdict; the whole run's only for the preset's own run (``whole_run``: no
    ``--ours-args``, which may cut it short)."""

    def say(ok: bool, what: str, figure: str) -> None:
        print(f"{what}: {'meets' if ok else 'MISSES'} ({figure})")

    to95 = result["ours_to_95_s"]
    say(to95 is not None and to95 <= TARGETS["ours_to_95_s"], "ours to 95% <= 60 s", _fmt(to95))
    run = result["ours_run_s"]
    if whole_run:
        say(run is not None and run <= TARGETS["ours_run_s"], "whole run <= 180 s", _fmt(run))
    else:
        print(f"whole run <= 180 s: not judged (--ours-args changed the preset's run; it took {_fmt(run)})")
    compile_s = result["ours_compile_s"]
    say(compile_s is not None and compile_s <= TARGETS["compile_s"], "compile <= 15 s", _fmt(compile_s))
    if with_sb3:
        sb3 = result["sb3_to_95_s"]
        if to95 is None:
            ok, figure = False, "ours did not reach 95%"
        elif sb3 is None:
            budget = result["sb3_budget_s"]
            ok, figure = True, f"SB3 did not reach 95% within {budget:.0f} s, {budget / to95:.1f}x ours"
        else:
            ok, figure = sb3 >= TARGETS["vs_sb3"] * to95, f"{sb3 / to95:.1f}x"
        say(ok, "ours reaches 95% >= 10x sooner than SB3", figure)


if __name__ == "__main__":
    main()
