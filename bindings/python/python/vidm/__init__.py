"""VIDM video inpainting: agent-environment factorization of egocentric video, on wgpu.

The library's own ``Factorizer`` and ``Stream`` (Rust), with NumPy arrays in and out::

    import numpy as np, vidm
    f = vidm.Factorizer(steps=10)                       # weights=None: the bundled tiny example model
    r = f.factorize(frames, masks)                      # frames uint8 [T,H,W,3], masks uint8/bool [T,H,W]
    r.env, r.agent, r.alpha, r.mask, r.point, r.abstraction, r.raw, r.timings
    f.factorize(bgr_frames, masks, encoding="bgr8")    # OpenCV's order; "rgba8" for [T,H,W,4]

Threads and reuse: a ``Factorizer`` loads its weights, uploads them and records its GPU programs
once, and every call reuses them. It and its ``Stream`` objects may be shared between threads: calls
run one at a time on its engine (a lock, waited for with the GIL released), and every call that
computes releases the GIL, so other Python threads run meanwhile. Inputs are copied once into the
library's buffers (so they may be changed or freed as soon as the call returns); every result array
is new and owned by its result. After the first call of a given batch size and step count, a call
allocates only host memory: its input copies, noise and latents, and the result arrays.
"""

import logging

from ._vidm import (
    Factored,
    Factorizer,
    Stream,
    VidmError,
    __version__,
    adapter_info,
    bundled_example,
    default_settings,
    read_manifest,
)

# The library's notes (an ignored schedule cache, what tuning times) reach `logging` under "vidm";
# a library adds no handler of its own, so nothing reaches stderr unless the host configures one.
logging.getLogger("vidm").addHandler(logging.NullHandler())

__all__ = [
    "Factored", "Factorizer", "Stream", "VidmError", "__version__", "adapter_info", "bundled_example", "default_settings", "read_manifest",
]
