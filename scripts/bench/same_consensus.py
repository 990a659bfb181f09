"""Whether two consensus files hold the same result: every tensor byte for byte and all
metadata, the summary's timings aside. For checking that a speed change changed nothing.

    python3 scripts/bench/same_consensus.py a.safetensors b.safetensors
"""

import json
import struct
import sys


def read(path):
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
        data = f.read()
    meta = header.pop("__metadata__", {})
    summary = json.loads(meta.get("summary", "{}"))
    summary.pop("seconds", None)
    meta["summary"] = summary
    tensors = {
        name: (t["dtype"], t["shape"], data[t["data_offsets"][0] : t["data_offsets"][1]])
        for name, t in header.items()
    }
    return meta, tensors


def main():
    (ma, ta), (mb, tb) = read(sys.argv[1]), read(sys.argv[2])
    bad = [k for k in sorted(set(ma) | set(mb)) if ma.get(k) != mb.get(k)]
    bad += [k for k in sorted(set(ta) | set(tb)) if ta.get(k) != tb.get(k)]
    if bad:
        print("differ:", ", ".join(bad))
        sys.exit(1)
    print(f"same: {len(ta)} tensors, metadata {', '.join(sorted(ma))}")


if __name__ == "__main__":
    main()
