#!/usr/bin/env bash
# A plain (non-editable) install works: build the wheel, install it into a fresh
# virtual environment, and from outside the checkout step a tiny world and run
# both console scripts' --help.  Usage: scripts/check_wheel.sh [python3]
set -euo pipefail
PY=${1:-python3}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
"$PY" -m pip wheel -qq --no-deps -w "$WORK/dist" "$ROOT"
WHEEL=$(ls "$WORK"/dist/sourceseek_jax-*.whl)
"$PY" -m zipfile -l "$WHEEL" | grep -q "sourceseek_jax/scenes/quadrotor.xml" \
  || { echo "check_wheel: $WHEEL lacks sourceseek_jax/scenes/quadrotor.xml" >&2; exit 1; }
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
print("wheel: one step of 2 worlds from", ss.__path__[0])
PY
"$WORK/venv/bin/sourceseek-train" --help | grep -q -- "--num-envs"
"$WORK/venv/bin/sourceseek-evaluate" --help | grep -q -- "--run"
echo "wheel: sourceseek-train --help and sourceseek-evaluate --help work"
