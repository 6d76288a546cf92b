#!/usr/bin/env python3
"""The features the workspace's test build turns on that crates/python's build alone does not.

The test command builds every member at once (`cargo test --workspace --features
astrodog/record`), then maturin builds the Python extension alone, and cargo resolves the
features of that build for the extension by itself: a dependency that the rest of the
workspace builds with more features is compiled again, with every crate above it. The
extension's Cargo.toml turns the same features on (its feature-unification section); this
script lists what differs, from `cargo tree` (nothing is compiled), and exits 1 if
anything does.

    python3 scripts/feature_gap.py
"""
import re
import subprocess
import sys


def features(args):
    out = subprocess.run(
        ["cargo", "tree", "--prefix", "none", "-f", "{p} [{f}]", *args],
        check=True, capture_output=True, text=True,
    ).stdout
    found = {}
    for line in out.splitlines():
        m = re.match(r"(\S+) (v\S+).*\[(.*)\]", line.replace(" (*)", "").strip())
        if m:
            found.setdefault((m[1], m[2]), set()).update(f for f in m[3].split(",") if f)
    return found


def main():
    ext = features(["-p", "astrodog-python", "-e", "normal,build"])
    ws = features(["--workspace", "--features", "astrodog/record", "-e", "normal,build,dev"])
    gaps = [(k, sorted(ws[k] - f)) for k, f in sorted(ext.items()) if k in ws and ws[k] - f]
    for (name, version), missing in gaps:
        print(f"{name} {version}: the workspace adds {', '.join(missing)}")
    print(f"{len(gaps)} of the extension's {len(ext)} crates are built with other features")
    return 1 if gaps else 0


if __name__ == "__main__":
    sys.exit(main())
