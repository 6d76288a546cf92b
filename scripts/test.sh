#!/usr/bin/env bash
# Every test: the Rust workspace (unit, scenario, CLI and server tests), the Python
# package (python/, built with maturin into a virtual environment under target/; then
# Stable-Baselines3 and RLlib on it in a second one, with torch), then the browser test
# of `astrodog serve`. Installs nothing by hand: what the tests need is
# installed here (Debian's chromium when /usr/bin/chromium is missing, and the npm
# packages of web/ and tests/browser/ from their lock files).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --features astrodog/record
target="$(pwd)/${CARGO_TARGET_DIR:-target}"
case "${CARGO_TARGET_DIR:-}" in /*) target="$CARGO_TARGET_DIR" ;; esac

# the Python package, as `pip install ./python` builds it, with the pinned packages of
# python/requirements-test.txt (maturin among them, so no isolated build environment)
# and in the dev profile, so that it reuses the crates cargo test has just compiled
# (every dependency and the simulator crates are at opt-level 3 there too)
python3 -m venv "$target/pyvenv"
"$target/pyvenv/bin/pip" install -q --disable-pip-version-check -r python/requirements-test.txt
# (maturin is run from the environment's bin/, so that goes first on PATH)
PATH="$target/pyvenv/bin:$PATH" MATURIN_PEP517_ARGS="--profile dev" \
  "$target/pyvenv/bin/pip" install -q --disable-pip-version-check --no-build-isolation --no-deps ./python
# the CLI cargo test has just built: the Ray trainer's test compares its run with
# `astrodog train`'s, and the browser test drives `astrodog serve`
bin="$target/debug/astrodog"
ASTRODOG_BIN="$bin" "$target/pyvenv/bin/python" -m pytest -q python/tests

# Stable-Baselines3 and RLlib need torch (about 5 GB with its CUDA packages: PyPI has no
# CPU-only wheel) and RLlib pins another gymnasium: a second environment of their own,
# python/requirements-torch.txt, with the same package (cargo's build is reused)
python3 -m venv "$target/pyvenv-torch"
"$target/pyvenv-torch/bin/pip" install -q --disable-pip-version-check -r python/requirements-torch.txt
PATH="$target/pyvenv-torch/bin:$PATH" MATURIN_PEP517_ARGS="--profile dev" \
  "$target/pyvenv-torch/bin/pip" install -q --disable-pip-version-check --no-build-isolation --no-deps ./python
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
