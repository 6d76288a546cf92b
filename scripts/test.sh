#!/usr/bin/env bash
# Every test: the Rust workspace (unit, scenario, CLI and server tests), the Python
# package (python/, built with maturin into a virtual environment under target/; then
# Stable-Baselines3 and RLlib on it in a second one, with torch), then the browser test
# of `astrodog serve`. Installs nothing by hand: what the tests need is
# installed here (Debian's chromium when /usr/bin/chromium is missing, and the npm
# packages of web/ and tests/browser/ from their lock files).
set -euo pipefail
cd "$(dirname "$0")/.."
# On CI (a clean clone, CI=true) the disk is the limit: torch's environment alone is
# about 6 GB installed, so no incremental state is kept (1 GB, of no use to a clean
# build), pip keeps no cache of its downloads, and what only the build needed is
# removed before that environment is made (see below). A developer's own checkout
# keeps all of it for the next run.
ci=false
[ "${CI:-}" = true ] && ci=true
if $ci; then export CARGO_INCREMENTAL=0; fi
pip=(--disable-pip-version-check --no-cache-dir -q)
cargo test --workspace --features astrodog/record
target="$(pwd)/${CARGO_TARGET_DIR:-target}"
case "${CARGO_TARGET_DIR:-}" in /*) target="$CARGO_TARGET_DIR" ;; esac

# the Python package, as `pip install ./python` builds it, with the pinned packages of
# python/requirements-test.txt (maturin among them, so no isolated build environment)
# and in the dev profile, so that it reuses the crates cargo test has just compiled
# (the physics step's, PPO's and the simulator's crates are at opt-level 3 there too)
python3 -m venv "$target/pyvenv"
"$target/pyvenv/bin/pip" install "${pip[@]}" -r python/requirements-test.txt
# the wheel is built once, for both environments (maturin is run from the environment's
# bin/, so that goes first on PATH)
rm -f "$target"/wheels/astrodog-*.whl
PATH="$target/pyvenv/bin:$PATH" MATURIN_PEP517_ARGS="--profile dev" \
  "$target/pyvenv/bin/pip" wheel "${pip[@]}" --no-build-isolation --no-deps -w "$target/wheels" ./python
wheel=$(ls "$target"/wheels/astrodog-*.whl)
"$target/pyvenv/bin/pip" install "${pip[@]}" --no-deps --force-reinstall "$wheel"
# the CLI cargo test has just built: the Ray trainer's test compares its run with
# `astrodog train`'s, and the browser test drives `astrodog serve`
bin="$target/debug/astrodog"
ASTRODOG_BIN="$bin" "$target/pyvenv/bin/python" -m pytest -q python/tests

# Stable-Baselines3 and RLlib need torch (about 5 GB with its CUDA packages: PyPI has no
# CPU-only wheel) and RLlib pins another gymnasium: a second environment of their own,
# python/requirements-torch.txt, with the same wheel. On CI the first environment and
# the build's intermediate files (all of target/debug but the CLI) go first: about 4.5 GB.
if $ci; then
  rm -rf "$target/pyvenv" "$target"/debug/{deps,build,incremental,examples,.fingerprint}
fi
python3 -m venv "$target/pyvenv-torch"
"$target/pyvenv-torch/bin/pip" install "${pip[@]}" -r python/requirements-torch.txt
"$target/pyvenv-torch/bin/pip" install "${pip[@]}" --no-deps --force-reinstall "$wheel"
"$target/pyvenv-torch/bin/python" -m pytest -q python/tests-torch

if [ ! -x /usr/bin/chromium ]; then
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq chromium >/dev/null
fi
npm ci --prefix web --no-audit --no-fund --loglevel=error
npm ci --prefix tests/browser --no-audit --no-fund --loglevel=error
ASTRODOG_BIN="$bin" node --test tests/browser/
