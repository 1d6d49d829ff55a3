#!/usr/bin/env python3
"""The example `external:CMD` embedder (protocol 1, see README.md here) run from a checkout
without installing anything but numpy and pyarrow: it is the Python client package's pixels
example (`python/phasebench_client/examples/pixels.py`), which reproduces the built-in `pixels`
embedder, so that a test can check that the harness loses nothing on the way.

    phasebench eval offline --data DIR --split test \
        --embedder "external:python3 benchmarks/external/pixels_client.py" --out OUT
"""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "python"))

from phasebench_client.examples.pixels import main  # noqa: E402

if __name__ == "__main__":
    main()
