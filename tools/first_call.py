"""How steady the first call is (issue 28): in a fresh process, build a factorizer (the bundled tiny
model unless --weights is given), then time its first `factorize` and the later ones on the bundled
example's clip. Prints one JSON line: the build's own report (`Factorizer.built`) and the calls'
milliseconds. Needs the `vidm` package (tools/build-wheel.sh) and NumPy, Pillow.

    python3 tools/first_call.py [--steps 5] [--calls 4] [--weights W.ckpt] [--schedules cached]
"""

import argparse
import json
import pathlib
import time

import numpy as np
from PIL import Image

import vidm


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--calls", type=int, default=4)
    p.add_argument("--weights")
    p.add_argument("--schedules")
    a = p.parse_args()
    example = vidm.bundled_example()
    names = sorted(pathlib.Path(example["frames"]).iterdir())
    frames = np.stack([np.asarray(Image.open(n).convert("RGB")) for n in names])
    masks = np.stack([np.asarray(Image.open(pathlib.Path(example["masks"]) / (n.stem + ".png")).convert("L")) for n in names])
    started = time.perf_counter()
    f = vidm.Factorizer(weights=a.weights, steps=a.steps, schedules=a.schedules)
    build_ms = (time.perf_counter() - started) * 1e3
    calls = []
    for _ in range(a.calls):
        t = time.perf_counter()
        f.factorize(frames, masks)
        calls.append((time.perf_counter() - t) * 1e3)
    later = sorted(calls[1:])[len(calls[1:]) // 2] if len(calls) > 1 else float("nan")
    print(json.dumps({
        "adapter": vidm.adapter_info()["adapter"],
        "steps": a.steps,
        "build_ms": round(build_ms, 1),
        "built": f.built,
        "calls_ms": [round(c, 1) for c in calls],
        "first_over_median_later": round(calls[0] / later, 3),
    }))


if __name__ == "__main__":
    main()
