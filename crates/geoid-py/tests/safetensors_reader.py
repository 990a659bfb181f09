"""A safetensors file as {name: (dtype, shape, raw bytes)} and its metadata, read by hand so
the tests need nothing beyond the wheel and pytest."""

import json
import struct
from pathlib import Path


def tensors_and_metadata(path: Path):
    raw = Path(path).read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    data = raw[8 + n :]
    tensors = {
        k: (v["dtype"], tuple(v["shape"]), data[v["data_offsets"][0] : v["data_offsets"][1]])
        for k, v in header.items()
    }
    return tensors, meta
