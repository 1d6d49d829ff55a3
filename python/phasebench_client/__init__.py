"""Serve a Python embedder to phasebench over its external-embedder protocol (version 1).

The harness writes one Arrow IPC stream to the process's stdin: schema `height: uint32`,
`width: uint32`, `image: binary` (row-major RGB, `height * width * 3` bytes), schema metadata
`phasebench.protocol = "1"`; each record batch is one request of N >= 1 images. The process
answers on stdout with one Arrow IPC stream of `embedding: fixed_size_list<float32>[D]`, one
record batch of N rows per request, in order, flushed; when stdin ends it exits.
"""

import sys
from typing import BinaryIO, Callable, Optional

import numpy as np
import pyarrow as pa

__all__ = ["PROTOCOL_VERSION", "ProtocolError", "serve"]
__version__ = "0.1.0"

PROTOCOL_VERSION = "1"

EmbedFn = Callable[[np.ndarray], np.ndarray]


class ProtocolError(RuntimeError):
    """A request or an embedding that breaks protocol 1."""


def _images(batch: pa.RecordBatch) -> list:
    heights = batch.column("height").to_numpy()
    widths = batch.column("width").to_numpy()
    images = batch.column("image").to_pylist()
    out = []
    for i, (h, w, b) in enumerate(zip(heights, widths, images)):
        h, w = int(h), int(w)
        if len(b) != h * w * 3:
            raise ProtocolError(f"image {i}: {len(b)} bytes, expected {h}x{w}x3")
        out.append(np.frombuffer(b, dtype=np.uint8).reshape(h, w, 3))
    return out


def _embed_batch(embed: EmbedFn, images: list) -> np.ndarray:
    """Calls `embed` once per run of equally sized images, in order."""
    rows = []
    start = 0
    while start < len(images):
        end = start + 1
        while end < len(images) and images[end].shape == images[start].shape:
            end += 1
        stack = np.stack(images[start:end])
        out = np.asarray(embed(stack), dtype=np.float32)
        if out.ndim != 2 or out.shape[0] != len(stack):
            raise ProtocolError(
                f"embed returned shape {out.shape} for {len(stack)} images; expected [N, D]"
            )
        rows.append(out)
        start = end
    return np.concatenate(rows)


def serve(embed: EmbedFn, stdin: Optional[BinaryIO] = None, stdout: Optional[BinaryIO] = None) -> None:
    """Answers every request on `stdin` (default the process's) with `embed`'s embeddings on
    `stdout` until the stream ends.

    `embed` takes `[N, H, W, 3]` uint8 RGB images and returns `[N, D]` float32; D must be the
    same for every call, and every value finite (the harness refuses NaN and infinities).
    """
    stdin = stdin if stdin is not None else sys.stdin.buffer
    stdout = stdout if stdout is not None else sys.stdout.buffer
    requests = pa.ipc.open_stream(stdin)
    version = (requests.schema.metadata or {}).get(b"phasebench.protocol")
    if version != PROTOCOL_VERSION.encode():
        raise ProtocolError(
            f"phasebench.protocol {version!r}; this client speaks {PROTOCOL_VERSION}"
        )
    writer = None
    dim = None
    for batch in requests:
        values = _embed_batch(embed, _images(batch))
        if dim is None:
            dim = values.shape[1]
            if dim < 1:
                raise ProtocolError("embeddings of width 0")
            schema = pa.schema([("embedding", pa.list_(pa.float32(), dim))])
            writer = pa.ipc.new_stream(stdout, schema)
        elif values.shape[1] != dim:
            raise ProtocolError(f"embedding width {values.shape[1]}, earlier {dim}")
        if not np.isfinite(values).all():
            raise ProtocolError("embed returned NaN or infinite values")
        flat = pa.array(values.reshape(-1), type=pa.float32())
        writer.write_batch(
            pa.record_batch([pa.FixedSizeListArray.from_arrays(flat, dim)], schema=schema)
        )
        stdout.flush()
    if writer is not None:
        writer.close()
