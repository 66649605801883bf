"""How steady the first frame is (issue 28), from Python: in a fresh process, build a factorizer
(the bundled tiny model unless --weights is given), open a stream on it, and time its first push
and the next --pushes ones, cycling through the bundled example's 4 frames. Prints one JSON line:
the build's own report (`Factorizer.built`), the first push, the median of the rest and their
ratio (1: the first frame is as fast as the later ones). Needs the `vidm` package
(tools/build-wheel.sh), NumPy and Pillow. `vidm bench --first-push` is the same row from Rust.

    python3 tools/first_call.py [--steps 5] [--pushes 50] [--weights W.ckpt --config C.yaml] [--schedules cached]
"""

import argparse
import json
import pathlib
import statistics
import time

import numpy as np
from PIL import Image

import vidm


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--pushes", type=int, default=50)
    p.add_argument("--weights")
    p.add_argument("--config")
    p.add_argument("--schedules")
    a = p.parse_args()
    example = vidm.bundled_example()
    names = sorted(pathlib.Path(example["frames"]).iterdir())
    frames = [np.asarray(Image.open(n).convert("RGB")) for n in names]
    masks = [np.asarray(Image.open(pathlib.Path(example["masks"]) / (n.stem + ".png")).convert("L")) for n in names]
    started = time.perf_counter()
    f = vidm.Factorizer(weights=a.weights, config=a.config, steps=a.steps, schedules=a.schedules)
    build_ms = (time.perf_counter() - started) * 1e3
    stream = vidm.Stream(f)
    pushes = []
    for i in range(1 + a.pushes):
        t = time.perf_counter()
        r = stream.push(frames[i % len(frames)], masks[i % len(masks)])
        pushes.append((time.perf_counter() - t) * 1e3)
    median = statistics.median(pushes[1:]) if a.pushes else float("nan")
    print(json.dumps({
        "adapter": vidm.adapter_info()["adapter"],
        "steps": a.steps,
        "build_ms": round(build_ms, 1),
        "built": f.built,
        "schedule_table": r.schedule_table,
        "first_push_ms": round(pushes[0], 1),
        "median_next_ms": round(median, 1),
        "next": a.pushes,
        "first_over_median": round(pushes[0] / median, 3),
    }))


if __name__ == "__main__":
    main()
