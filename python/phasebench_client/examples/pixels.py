"""The built-in `pixels` embedder in numpy, served with `phasebench_client.serve`: each image
box-filtered to 16x16 (cell of pixel y = y * 16 // H), flattened, L2-normalized (a black image
stays zero). A test checks that it scores exactly as `--embedder pixels`.

    phasebench eval offline --data DIR --split test \
        --embedder "external:python3 -m phasebench_client.examples.pixels" --out OUT
"""

import numpy as np

from phasebench_client import serve

SIDE = 16


def embed_one(image: np.ndarray) -> np.ndarray:
    """[H, W, 3] uint8 -> [SIDE * SIDE * 3] float32, unit length."""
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


def embed(images: np.ndarray) -> np.ndarray:
    """[N, H, W, 3] uint8 -> [N, 768] float32."""
    return np.stack([embed_one(im) for im in images])


def main() -> None:
    serve(embed)


if __name__ == "__main__":
    main()
