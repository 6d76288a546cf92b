#!/usr/bin/env bash
# The README's time-to-page figure: from `git clone` to the run command's page answering,
# with an empty target directory and an empty CARGO_HOME (crates downloaded count; npm's
# packages come from the registry). Run it with nothing else on the machine:
#   scripts/time_to_page.sh [REPO]        (default: this repository)
# Prints the seconds from the clone's start to the first HTTP 200 of the page.
set -euo pipefail
repo="$(cd "${1:-$(dirname "$0")/..}" && pwd)"
work="$(mktemp -d)"
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT
export CARGO_HOME="$work/cargo-home"
start=$(date +%s.%N)
git clone -q "$repo" "$work/clone"
cd "$work/clone"
# the run command of README.md, as written there
cmd="$(awk '/<!-- run-command -->/{f=1;next} f&&/^```sh/{g=1;next} g&&/^```/{exit} g{print}' README.md)"
echo "run command: $cmd" >&2
bash -c "$cmd" > "$work/run.log" 2>&1 &
until curl -fsS -o /dev/null http://127.0.0.1:8080/ 2>/dev/null; do
  if ! kill -0 $! 2>/dev/null; then echo "the run command ended:" >&2; tail -20 "$work/run.log" >&2; exit 1; fi
  sleep 1
done
end=$(date +%s.%N)
echo "crates downloaded: $(ls "$CARGO_HOME/registry/cache/"*/ 2>/dev/null | wc -l)" >&2
echo "$end - $start" | bc
