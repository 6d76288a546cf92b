#!/usr/bin/env python3
"""The dependency builds of crates/python that the workspace's test build does not make.

The test command builds every member at once (`cargo test --workspace --features
astrodog/record`), then maturin builds the Python extension alone, and cargo resolves the
features of that build for the extension by itself: a dependency built with fewer
features than the rest of the workspace asks for is compiled again, with every crate
above it. The extension's Cargo.toml turns the same features on (its feature-unification
sections); this script lists every crate that the extension's build would make with a
feature set the workspace's build does not have, from `cargo tree` (nothing is compiled),
and exits 1 if there is one.

    python3 scripts/feature_gap.py
"""
import re
import subprocess
import sys


def builds(args):
    """{(name, version): {frozenset of features}}: each build `cargo tree` shows. A crate
    used at compile time (by a proc macro or a build script) and at run time can be built
    twice, with two feature sets."""
    out = subprocess.run(
        ["cargo", "tree", "--prefix", "none", "-f", "{p} [{f}]", *args],
        check=True, capture_output=True, text=True,
    ).stdout
    found = {}
    for line in out.splitlines():
        m = re.match(r"(\S+) (v\S+).*\[(.*)\]", line.replace(" (*)", "").strip())
        if m:
            feats = frozenset(f for f in m[3].split(",") if f)
            found.setdefault((m[1], m[2]), set()).add(feats)
    return found


def main():
    ext = builds(["-p", "astrodog-python", "-e", "normal,build"])
    ws = builds(["--workspace", "--features", "astrodog/record", "-e", "normal,build,dev"])
    gaps = []
    for key, sets in sorted(ext.items()):
        if key[0] == "astrodog-python":
            continue
        for feats in sets - ws.get(key, set()):
            gaps.append((key, feats))
    for (name, version), feats in gaps:
        have = " or ".join("[" + ",".join(sorted(f)) + "]" for f in ws.get((name, version), []))
        print(f"{name} {version}: [{','.join(sorted(feats))}] here, the workspace builds {have}")
    print(f"{len(gaps)} of the extension's dependency builds differ from the workspace's")
    return 1 if gaps else 0


if __name__ == "__main__":
    sys.exit(main())
