#!/usr/bin/env python3
"""A complete `external:CMD` embedder for phasebench (protocol 1, see README.md here): it
reproduces the built-in `pixels` embedder (16x16 box filter, flattened, L2-normalized) in
numpy, so that a test can check that the harness loses nothing on the way.

    phasebench eval offline --data DIR --split test \
        --embedder "external:python3 benchmarks/external/pixels_client.py" --out OUT

Needs: pip install pyarrow numpy
"""

import sys

import numpy as np
import pyarrow as pa

SIDE = 16


def embed(image: np.ndarray) -> np.ndarray:
    """[H, W, 3] uint8 -> [SIDE * SIDE * 3] float32, unit length (a black image stays zero)."""
    h, w, _ = image.shape
    cells_y = (np.arange(h) * SIDE) // h
    cells_x = (np.arange(w) * SIDE) // w
    cell = (cells_y[:, None] * SIDE + cells_x[None, :]).reshape(-1)
    pixels = image.reshape(-1, 3).astype(np.float64) / 255.0
    sums = np.zeros((SIDE * SIDE, 3))
    np.add.at(sums, cell, pixels)
    counts = np.maximum(np.bincount(cell, minlength=SIDE * SIDE), 1)[:, None]
    v = (sums / counts).reshape(-1)
    return (v / max(np.sqrt((v * v).sum()), 1e-12)).astype(np.float32)


def main() -> None:
    requests = pa.ipc.open_stream(sys.stdin.buffer)
    if requests.schema.metadata.get(b"phasebench.protocol") != b"1":
        sys.exit("unsupported protocol: " + repr(requests.schema.metadata))
    dim = SIDE * SIDE * 3
    schema = pa.schema([("embedding", pa.list_(pa.float32(), dim))])
    out = sys.stdout.buffer
    writer = None
    for batch in requests:
        heights = batch.column("height").to_numpy()
        widths = batch.column("width").to_numpy()
        images = batch.column("image").to_pylist()
        rows = [
            embed(np.frombuffer(b, dtype=np.uint8).reshape(int(h), int(w), 3))
            for h, w, b in zip(heights, widths, images)
        ]
        values = pa.array(np.concatenate(rows), type=pa.float32())
        reply = pa.record_batch([pa.FixedSizeListArray.from_arrays(values, dim)], schema=schema)
        if writer is None:
            writer = pa.ipc.new_stream(out, schema)
        writer.write_batch(reply)
        out.flush()
    if writer is not None:
        writer.close()


if __name__ == "__main__":
    main()
