"""Whether two consensus files hold the same result: every tensor byte for byte and all
metadata, the summary's timings aside. For checking that a speed change changed nothing.

Files of different formats are compared on what they share: format 2 dropped
`{m}_target_view` (checked here to be the view that `{m}_target_offsets` gives each row) and
stores integer `{m}_target_pixel` as u16 (compared as the f32 values format 1 holds); format 3
stores `{m}_target_voxels` as u16 where they fit (compared as u32); the `format` entry itself
is then reported, not counted as a difference.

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


def canonical(meta, tensors):
    """Format-1 tensors of a file of any format: target views checked and dropped, pixels as
    f32, voxel counts as u32."""
    out = dict(tensors)
    for name in [n for n in tensors if n.endswith("_target_view")]:
        dtype, shape, data = out.pop(name)
        offsets = struct.unpack(f"<{len(tensors[name[:-4] + 'offsets'][2]) // 4}i",
                                tensors[name[:-4] + "offsets"][2])
        views = struct.unpack(f"<{len(data) // 4}i", data)
        expect = [i for i in range(len(offsets) - 1) for _ in range(offsets[i + 1] - offsets[i])]
        if list(views) != expect:
            raise SystemExit(f"{name} disagrees with the offsets")
    for name, (dtype, shape, data) in list(out.items()):
        if name.endswith("_target_pixel") and dtype == "U16":
            values = struct.unpack(f"<{len(data) // 2}H", data)
            out[name] = ("F32", shape, struct.pack(f"<{len(values)}f", *values))
        if name.endswith("_target_voxels") and dtype == "U16":
            values = struct.unpack(f"<{len(data) // 2}H", data)
            out[name] = ("U32", shape, struct.pack(f"<{len(values)}I", *values))
    meta = dict(meta)
    meta.pop("format", None)
    return meta, out


def main():
    (ma, ta), (mb, tb) = read(sys.argv[1]), read(sys.argv[2])
    if ma.get("format") != mb.get("format"):
        print(f"formats {ma.get('format')} and {mb.get('format')}: comparing what they share")
        (ma, ta), (mb, tb) = canonical(ma, ta), canonical(mb, tb)
    bad = [k for k in sorted(set(ma) | set(mb)) if ma.get(k) != mb.get(k)]
    bad += [k for k in sorted(set(ta) | set(tb)) if ta.get(k) != tb.get(k)]
    if bad:
        print("differ:", ", ".join(bad))
        sys.exit(1)
    print(f"same: {len(ta)} tensors, metadata {', '.join(sorted(ma))}")


if __name__ == "__main__":
    main()
