#!/usr/bin/env bash
# A plain (non-editable) install works: build the wheel, install it into a fresh
# virtual environment, and from outside the checkout step a tiny world and run
# the console scripts' --help.  Usage: scripts/check_wheel.sh [python3]
set -euo pipefail
PY=${1:-python3}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
# Built from the tracked files alone, as from a fresh clone: a checkout's build/ or
# egg-info (left by an editable install) can put modules into the wheel that the
# project's own package list leaves out.
mkdir "$WORK/src"
git -C "$ROOT" ls-files -z | (cd "$ROOT" && tar --null -T - -cf -) | tar -xf - -C "$WORK/src"
"$PY" -m pip wheel -qq --no-deps -w "$WORK/dist" "$WORK/src"
WHEEL=$(ls "$WORK"/dist/sourceseek_jax-*.whl)
# The wheel's file list, read once: grep -q on a pipe would stop reading early and,
# under pipefail, fail the check with the lister's broken pipe.
"$PY" -m zipfile -l "$WHEEL" > "$WORK/contents"
grep -q "sourceseek_jax/scenes/quadrotor.xml" "$WORK/contents" \
  || { echo "check_wheel: $WHEEL lacks sourceseek_jax/scenes/quadrotor.xml" >&2; exit 1; }
# Every module of the checkout's package is in the wheel (a subpackage left out of
# pyproject.toml's packages would be missing).
for module in $(cd "$ROOT" && find sourceseek_jax -name "*.py" | sort); do
  grep -q "^$module " "$WORK/contents" \
    || { echo "check_wheel: $WHEEL lacks $module" >&2; exit 1; }
done
"$PY" -m venv "$WORK/venv"
"$WORK/venv/bin/python" -m pip install -qq "$WHEEL"
cd "$WORK"  # nothing of the checkout is importable from here
"$WORK/venv/bin/python" - <<'PY'
import jax, jax.numpy as jnp
import sourceseek_jax as ss
assert "site-packages" in ss.__path__[0], ss.__path__
env = ss.SourceSeekEnv(ss.EnvConfig(num_envs=2, num_trees=5))
vec = ss.AutoResetVecEnv(env)
states = vec.step(vec.reset(jax.random.split(jax.random.key(0), 2)), jnp.zeros(2, jnp.int32))
assert states.obs.shape == (2, env.observation_size) and bool(jnp.all(jnp.isfinite(states.obs)))
from sourceseek_jax.agents.baselines import baseline_policies
from sourceseek_jax.agents.dqn.train import make_train
assert baseline_policies(env.config) and make_train
print("wheel: one step of 2 worlds from", ss.__path__[0], "and the learner and searchers import")
PY
# Each --help is read into a file first (grep -q on a pipe would stop early; see above).
for command in sourceseek-train sourceseek-evaluate sourceseek-render; do
  "$WORK/venv/bin/$command" --help > "$WORK/help"
  # The usage line names the command the user ran, not train.py or python -m ...
  grep -q "^usage: $command " "$WORK/help" || { echo "check_wheel: $command --help: $(head -1 "$WORK/help")" >&2; exit 1; }
done
"$WORK/venv/bin/sourceseek-train" --help > "$WORK/help" && grep -q -- "--num-envs" "$WORK/help"
"$WORK/venv/bin/sourceseek-evaluate" --help > "$WORK/help" && grep -q -- "--worlds" "$WORK/help"
"$WORK/venv/bin/sourceseek-render" --help > "$WORK/help" && grep -q -- "--policies" "$WORK/help"
echo "wheel: sourceseek-train, sourceseek-evaluate and sourceseek-render --help work and name themselves"
