"""Issue 21's parity: one request through the four front ends — `vidm factor`'s flags, the library's
settings (examples/factorize_clip.rs), the C ABI's vidm_options (bindings/c/tests/c/planes.c) and
Python's keywords — gives byte-identical outputs, every output the CLI writes included (the raw frame
and the abstraction, read from its grid); and the settings each front end starts from are the
library's."""

import os
import pathlib
import subprocess

import numpy as np
import pytest
from PIL import Image

import vidm
from conftest import REPO, read_mask, read_rgb, write_clip

# Every setting that shapes the outputs, away from its default, and a clip longer than one sample
# so that fps chooses the context.
STEPS, SEED, BATCH, DILATION, DOT_RADIUS, DOT_COLOUR, FPS = 2, 11, 3, 5, 3, (255, 0, 128), 10.0
ORDER = [0, 1, 2, 3, 2, 1]
PLANES = ("env", "agent", "alpha", "mask", "raw", "abstraction")


def target_dir() -> pathlib.Path:
    return pathlib.Path(os.environ.get("CARGO_TARGET_DIR") or REPO / "target") / "release"


def built(path: pathlib.Path, *cargo: str) -> pathlib.Path:
    """`path`, built with `cargo build --release *cargo` when missing."""
    if not path.exists():
        subprocess.run(["cargo", "build", "--release", "-q", *cargo], cwd=REPO, check=True)
    return path


@pytest.fixture(scope="module")
def request_clip(clip, tmp_path_factory):
    frames, masks = clip
    folder = tmp_path_factory.mktemp("clip")
    raw, mask_dir = write_clip(folder, frames[ORDER], masks[ORDER])
    return frames[ORDER], masks[ORDER], raw, mask_dir


def from_cli(vidm_bin, example, raw, masks, out) -> list:
    subprocess.run(
        [vidm_bin, "factor", "--frames", raw, "--masks", masks, "--out", out, "--weights", example["weights"],
         "--config", example["config"], "--steps", str(STEPS), "--seed", str(SEED), "--batch", str(BATCH),
         "--dilation", str(DILATION), "--dot-radius", str(DOT_RADIUS), "--dot-colour", ",".join(map(str, DOT_COLOUR)),
         "--fps", str(FPS)],
        check=True, capture_output=True,
    )
    results = []
    for env in sorted((out / "env").glob("*.png")):
        agent = np.asarray(Image.open(out / "agent" / env.name))
        e = read_rgb(env)
        h, w = e.shape[:2]
        # The grid's bottom row of tiles: raw | mask | env | abstraction, under its caption banner.
        tiles = read_rgb(out / "grid" / env.name)[-h:]
        assert (tiles[:, 2 * w:3 * w] == e).all(), "the grid's third tile is env"
        alpha = agent[..., 3]
        results.append({"env": e, "agent": agent[..., :3], "alpha": alpha, "mask": read_mask(out / "mask" / env.name),
                        "raw": tiles[:, :w], "abstraction": tiles[:, 3 * w:4 * w]})
    return results


def read_planes(out: pathlib.Path, count: int, size: int) -> list:
    shapes = {"alpha": (size, size), "mask": (size, size)}
    return [{p: np.fromfile(out / f"{i}.{p}", np.uint8).reshape(shapes.get(p, (size, size, 3))) for p in PLANES}
            for i in range(count)]


def from_settings(example, raw, masks, out, size) -> list:
    exe = built(target_dir() / "examples" / "factorize_clip", "--example", "factorize_clip")
    subprocess.run(
        [exe, raw, masks, out, f"weights={example['weights']}", f"config={example['config']}", f"steps={STEPS}",
         f"seed={SEED}", f"batch={BATCH}", f"dilation={DILATION}", f"dot_radius={DOT_RADIUS}",
         f"dot_colour={','.join(map(str, DOT_COLOUR))}", f"fps={FPS}"],
        check=True,
    )
    return read_planes(out, len(ORDER), size)


def from_c(example, frames, masks, work: pathlib.Path, size) -> list:
    # The newest libvidm_c.so cargo left: `cargo test -p vidm-c` writes deps/, `cargo build` the folder.
    built_libs = [d for d in (target_dir(), target_dir() / "deps") if (d / "libvidm_c.so").exists()]
    if built_libs:
        lib = max(built_libs, key=lambda d: (d / "libvidm_c.so").stat().st_mtime)
    else:
        lib = built(target_dir() / "libvidm_c.so", "-p", "vidm-c").parent
    c = REPO / "bindings" / "c"
    work.mkdir()
    exe = work / "planes"
    subprocess.run(
        ["cc", "-std=c11", "-Wall", "-Wextra", "-Werror", "-O1", "-I", c / "include", c / "tests" / "c" / "planes.c",
         "-L", lib, f"-Wl,-rpath,{lib}", "-lvidm_c", "-o", exe],
        check=True,
    )
    h, w = frames.shape[1:3]
    (work / "size.txt").write_text(f"{w} {h}\n")
    for i, (f, m) in enumerate(zip(frames, masks)):
        (work / f"frame_{i}.rgb").write_bytes(f.tobytes())
        (work / f"mask_{i}.rgb").write_bytes(np.repeat(m[..., None], 3, axis=2).tobytes())
    (work / "out").mkdir()
    env = {k: v for k, v in os.environ.items() if k != "LD_LIBRARY_PATH"}  # the rpath's library, not another
    subprocess.run(
        [exe, work, str(len(frames)), example["weights"], example["config"], str(STEPS), str(SEED), str(BATCH),
         str(DILATION), str(DOT_RADIUS), ",".join(map(str, DOT_COLOUR)), str(FPS)],
        check=True, env=env,
    )
    return read_planes(work / "out", len(frames), size)


def from_python(example, frames, masks) -> list:
    f = vidm.Factorizer(weights=example["weights"], config=example["config"], steps=STEPS, seed=SEED, batch=BATCH,
                        dilation=DILATION, dot_radius=DOT_RADIUS, dot_colour=list(DOT_COLOUR))
    return [{p: getattr(r, p) for p in PLANES} for r in f.factorize_clip(frames, masks, fps=FPS)]


@pytest.mark.parity
def test_one_request_gives_the_same_bytes_through_every_front_end(vidm_bin, example, request_clip, tmp_path):
    frames, masks, raw, mask_dir = request_clip
    python = from_python(example, frames, masks)
    size = python[0]["env"].shape[0]
    others = {
        "vidm factor": from_cli(vidm_bin, example, raw, mask_dir, tmp_path / "cli"),
        "the library's settings": from_settings(example, raw, mask_dir, tmp_path / "settings", size),
        "the C ABI": from_c(example, frames, masks, tmp_path / "c", size),
    }
    assert len(python) == len(ORDER)
    assert any((r["env"] != r["raw"]).any() for r in python), "the clip has agent pixels to inpaint"
    assert any((r["abstraction"] == DOT_COLOUR).all(axis=2).any() for r in python), "the dot is drawn in its colour"
    for name, results in others.items():
        assert len(results) == len(python), name
        for i, (ours, theirs) in enumerate(zip(python, results)):
            for plane in PLANES:
                differing = int((ours[plane] != theirs[plane]).sum())
                assert differing == 0, f"frame {i} {plane}: {differing} bytes differ between Python and {name}"


def test_every_front_end_starts_from_the_librarys_settings():
    """Python's keyword defaults resolve to the library's FactorizerSettings::default() (the CLI's
    and C's are compared with it in src/cli/args.rs and bindings/c/src/options.rs)."""
    defaults = vidm.default_settings()
    assert defaults["steps"] == 200 and defaults["eta"] == 1.0, "VIDM's own sampling"
    built_ = vidm.Factorizer().settings
    assert {**built_, "adapter": None} == {**defaults, "adapter": None}
    ldm = vidm.Factorizer(inpainter="temporal", size=64).settings
    assert (ldm["inpainter"], ldm["steps"], ldm["eta"]) == ("temporal", None, None)
    with_segmenter = vidm.Factorizer(inpainter="temporal", size=64,
                                     segmenter=REPO / "tests/fixtures/deeplab/resnet101-reduced.pth").settings
    assert with_segmenter["segmenter"]["seg_size"] == 520 and with_segmenter["segmenter"]["agent_class"] == []


def test_bgr_and_rgba_frames_equal_rgb(factorizer, clip):
    """OpenCV's BGR arrays and RGBA arrays give the RGB call's bytes (the library's PixelView)."""
    frames, masks = clip
    rgb = factorizer.factorize(frames, masks)
    for encoding, converted in [
        ("bgr8", frames[..., ::-1].copy()),
        ("rgba8", np.concatenate([frames, np.full_like(frames[..., :1], 9)], axis=3)),
    ]:
        other = factorizer.factorize(converted, masks, encoding=encoding)
        for plane in PLANES:
            assert (getattr(rgb, plane) == getattr(other, plane)).all(), f"{encoding} {plane}"
        pushed = vidm.Stream(factorizer).push(converted[0], masks[0], encoding=encoding)
        assert pushed.frame == 0
    with pytest.raises(ValueError, match="got 3 channels"):
        factorizer.factorize(frames, masks, encoding="rgba8")
    with pytest.raises(ValueError, match='encoding="yuv": expected "rgb8", "bgr8" or "rgba8"'):
        factorizer.factorize(frames, masks, encoding="yuv")


def test_a_stream_push_encodes_its_own_frame(factorizer, clip):
    """Issue 22: the stream keeps its frames' latents on the device, so each push runs the VQ encoder
    on its new frame alone (the library's CallTimes, as C's vidm_result_encoded_frames)."""
    frames, masks = clip
    stream = vidm.Stream(factorizer, fps=2.8)
    pushed = [stream.push(frames[i], masks[i]) for i in (0, 1, 2, 3, 2)]
    assert [r.encoded_frames for r in pushed] == [1, 1, 1, 1, 1]
    assert factorizer.factorize(frames, masks).encoded_frames == 4, "a call encodes each frame of its clip"
