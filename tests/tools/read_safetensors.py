#!/usr/bin/env python3
"""Independent reader for tests/weights.rs: opens a safetensors file with the `safetensors`
package (numpy framework) and prints its metadata and, per tensor, dtype, shape, an FNV-1a
64-bit checksum of the raw little-endian bytes, the float64 sum and every value as JSON.

Usage: read_safetensors.py FILE
Needs: pip install safetensors numpy
"""
import json
import sys

import numpy as np
from safetensors import safe_open


def fnv1a64(data: bytes) -> int:
    h = 0xCBF29CE484222325
    for b in data:
        h ^= b
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def main() -> None:
    path = sys.argv[1]
    out = {"metadata": None, "tensors": {}}
    with safe_open(path, framework="np") as f:
        out["metadata"] = f.metadata()
        for name in f.keys():
            arr = f.get_tensor(name)
            raw = np.ascontiguousarray(arr).astype(arr.dtype.newbyteorder("<"), copy=False).tobytes()
            out["tensors"][name] = {
                "dtype": str(arr.dtype),
                "shape": list(arr.shape),
                "fnv1a64": format(fnv1a64(raw), "016x"),
                "sum": float(arr.astype(np.float64).sum()),
                "values": arr.astype(np.float64).ravel().tolist(),
            }
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main()
