#!/usr/bin/env bash
# Every test: the Rust workspace (unit, scenario, CLI and server tests), then the
# browser test of `astrodog serve`. Installs nothing by hand: what the tests need is
# installed here (Debian's chromium when /usr/bin/chromium is missing, and the npm
# packages of web/ and tests/browser/ from their lock files).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --features astrodog/record

# the browser test drives the debug binary that cargo test has just built
bin="$(pwd)/${CARGO_TARGET_DIR:-target}/debug/astrodog"
case "${CARGO_TARGET_DIR:-}" in /*) bin="$CARGO_TARGET_DIR/debug/astrodog" ;; esac
if [ ! -x /usr/bin/chromium ]; then
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq chromium >/dev/null
fi
npm ci --prefix web --no-audit --no-fund --loglevel=error
npm ci --prefix tests/browser --no-audit --no-fund --loglevel=error
ASTRODOG_BIN="$bin" node --test tests/browser/
