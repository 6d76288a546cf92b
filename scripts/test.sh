#!/usr/bin/env bash
# Every test: the Rust workspace (unit, scenario and CLI tests). Installs nothing by
# hand: what the tests need is installed here.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace
