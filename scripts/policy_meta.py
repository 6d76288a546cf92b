#!/usr/bin/env python3
"""Copies a policy file with entries of its header's metadata set: the network, its
normaliser and its checksum (over the tensors alone) unchanged.

    python3 scripts/policy_meta.py IN.safetensors OUT.safetensors key=value [key=value ...]

For example, the network of robust.b.safetensors flown with the aimed landing hold:

    python3 scripts/policy_meta.py policies/robust.b.safetensors policies/robust.safetensors \\
        hold_pose=aim derived_from=robust.b.safetensors
"""
import json
import os
import struct
import sys


def main(argv):
    if len(argv) < 4 or any("=" not in a for a in argv[3:]):
        sys.exit(__doc__)
    src, dst, pairs = argv[1], argv[2], [a.split("=", 1) for a in argv[3:]]
    with open(src, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    meta = header.setdefault("__metadata__", {})
    if meta.get("format") != "astrodog-policy/1":
        sys.exit(f"{src}: not an astrodog policy file")
    for k, v in pairs:
        meta[k] = v
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    tmp = dst + ".tmp"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(text)) + text + data[8 + n :])
    os.replace(tmp, dst)


if __name__ == "__main__":
    main(sys.argv)
