"""Shared fixtures: the `vidm` binary cargo built (the CLI the package is compared with), the bundled
example's clip as arrays, and running `vidm factor` on a clip."""

import csv
import os
import pathlib
import subprocess

import numpy as np
import pytest
from PIL import Image

import vidm

REPO = pathlib.Path(__file__).resolve().parents[3]
STEPS = 3
SEED = 7


@pytest.fixture(scope="session")
def vidm_bin() -> pathlib.Path:
    """target/release/vidm (under $CARGO_TARGET_DIR when set), built with cargo if it is missing."""
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR") or REPO / "target")
    exe = target / "release" / "vidm"
    if not exe.exists():
        subprocess.run(["cargo", "build", "--release", "--bin", "vidm"], cwd=REPO, check=True)
    return exe


@pytest.fixture(scope="session")
def example() -> dict:
    return vidm.bundled_example()


def read_rgb(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB"))


def read_mask(path) -> np.ndarray:
    """A grey mask PNG of any channel count as uint8 [H, W] (its channels must agree)."""
    a = np.asarray(Image.open(path))
    if a.ndim == 3:
        assert (a[..., :3] == a[..., :1]).all(), f"{path}: the mask's channels differ"
        a = a[..., 0]
    return np.ascontiguousarray(a)


@pytest.fixture(scope="session")
def clip(example) -> tuple:
    """The bundled example's 4 frames and masks: uint8 [4, H, W, 3] and uint8 [4, H, W]."""
    frames = sorted(pathlib.Path(example["frames"]).glob("*.png"))
    masks = sorted(pathlib.Path(example["masks"]).glob("*.png"))
    return np.stack([read_rgb(f) for f in frames]), np.stack([read_mask(m) for m in masks])


@pytest.fixture(scope="session")
def factorizer() -> vidm.Factorizer:
    return vidm.Factorizer(steps=STEPS, seed=SEED)


def write_clip(folder: pathlib.Path, frames: np.ndarray, masks: np.ndarray) -> tuple:
    (folder / "raw").mkdir(parents=True)
    (folder / "masks").mkdir()
    for i, (f, m) in enumerate(zip(frames, masks)):
        Image.fromarray(f).save(folder / "raw" / f"frame_{i:04}.png")
        Image.fromarray(m).save(folder / "masks" / f"frame_{i:04}.png")
    return folder / "raw", folder / "masks"


def run_factor(vidm_bin, example, out: pathlib.Path, *inputs, fps: float = 30.0) -> list:
    """`vidm factor` with `inputs` (its --frames, --masks or --segmenter flags) and the bundled
    weights; per frame {env, agent RGB, alpha, mask, point}, read from its files."""
    subprocess.run(
        [vidm_bin, "factor", *inputs, "--out", out, "--weights", example["weights"], "--config", example["config"],
         "--steps", str(STEPS), "--seed", str(SEED), "--fps", str(fps)],
        check=True, capture_output=True,
    )
    with open(out / "points.csv", newline="") as f:
        points = {row["frame"]: (int(row["x"]), int(row["y"])) if row["x"] else None for row in csv.DictReader(f)}
    results = []
    for env in sorted((out / "env").glob("*.png")):
        agent = np.asarray(Image.open(out / "agent" / env.name))
        assert agent.shape[-1] == 4, "agent/ is RGBA"
        results.append({
            "env": read_rgb(env),
            "agent": agent[..., :3],
            "alpha": agent[..., 3],
            "mask": read_mask(out / "mask" / env.name),
            "point": points[env.stem],
        })
    return results


def assert_same(result: vidm.Factored, cli: dict, what: str) -> None:
    """`result` equals the CLI's files pixel for pixel."""
    for plane in ("env", "agent", "alpha"):
        ours, theirs = getattr(result, plane), cli[plane]
        assert ours.shape == theirs.shape, f"{what} {plane}: shape {ours.shape} vs the CLI's {theirs.shape}"
        differing = int((ours != theirs).sum())
        assert differing == 0, f"{what} {plane}: {differing} of {ours.size} values differ from the CLI's"
    assert (result.mask == cli["mask"]).all(), f"{what}: the mask differs from the CLI's mask/"
    assert result.point == cli["point"], f"{what}: point {result.point} vs the CLI's {cli['point']}"
