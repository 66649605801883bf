"""Bad inputs and settings: ValueError with the library's messages in Python's words (steps=0); engine
failures VidmError."""

import subprocess
import sys

import numpy as np
import pytest

import vidm
from conftest import REPO

SEGMENTER = REPO / "tests/fixtures/deeplab/resnet101-reduced.pth"


@pytest.fixture(scope="module")
def inputs(clip):
    return clip


@pytest.mark.parametrize(
    "make, words",
    [
        (lambda f, m: (f.astype(np.float32), m), "frames: expected uint8 [T, H, W, 3] (RGB), got dtype float32"),
        (lambda f, m: (f[0], m), "frames: expected uint8 [T, H, W, 3] (RGB), got shape"),
        (lambda f, m: (f[..., :2].copy(), m), "got 2 channels"),
        (lambda f, m: (f[:, :, ::2], m[:, :, ::2]), "frames: the array is not C-contiguous"),
        (lambda f, m: (f, m[:, :, ::2]), "masks: the array is not C-contiguous"),
        (lambda f, m: (f.tolist(), m), "frames: expected a NumPy array uint8 [T, H, W, 3] (RGB), got list"),
        (lambda f, m: (f, m.astype(np.int32)), "masks: expected uint8 or bool [T, H, W], got dtype"),
        (lambda f, m: (f, m[:3]), "4 names, 4 frames and 3 masks: they must pair up"),
        (lambda f, m: (f, m[:, :40].copy()), "frame 0: the frame is 96x80 and its mask 96x40: they must share a non-empty size"),
        (lambda f, m: (f[:2], m[:2]), "the clip: 2 frame(s) (frame 0, frame 1); the model needs at least 4"),
        (lambda f, m: (f[:, :0], m[:, :0]), "frame 0: the image is 96x0; it must not be empty"),
        (lambda f, m: (f[:0], m[:0]), "frames is 0: give the clip's frames"),
        (lambda f, m: (f, None), "no masks and no segmenter: give each frame's mask, or set segmenter to segment the frames"),
    ],
)
def test_bad_inputs_are_value_errors(factorizer, inputs, make, words):
    frames, masks = make(*inputs)
    with pytest.raises(ValueError) as e:
        factorizer.factorize(frames, masks)
    assert words in str(e.value)
    with pytest.raises(ValueError) as e:
        factorizer.factorize_clip(frames, masks)
    assert words in str(e.value)


def test_bad_targets_and_fps(factorizer, inputs):
    frames, masks = inputs
    for target in (4, -5):
        with pytest.raises(ValueError, match=f"target frame {target}: the clip has 4 frames"):
            factorizer.factorize(frames, masks, target=target)
    # Issue 29: every entry point, its number as people write it (1e300, not 301 digits).
    for fps, text in [(-1.0, "-1"), (0.0, "0"), (float("nan"), "NaN"), (float("inf"), "inf"), (1e300, "1e300")]:
        words = rf"fps={text}: must be a finite number in \(0, 10000\]"
        with pytest.raises(ValueError, match=words):
            factorizer.factorize_clip(frames, masks, fps=fps)
        with pytest.raises(ValueError, match=words):
            vidm.Stream(factorizer, fps=fps)
        with pytest.raises(ValueError, match=words):
            factorizer.factorize_batch(REPO / "no-such-manifest.txt", REPO / "target/no-such-out", fps=fps)


def test_bad_stream_pushes(factorizer, inputs):
    frames, masks = inputs
    stream = vidm.Stream(factorizer, fps=30.0)
    with pytest.raises(ValueError, match=r"stream frame 0: the frame is 96x80 and its mask 96x20"):
        stream.push(frames[0], masks[0, :20].copy())
    with pytest.raises(ValueError, match=r"frame: expected uint8 \[H, W, 3\] \(RGB\), got shape \[4, 80, 96, 3\]"):
        stream.push(frames, masks[0])
    with pytest.raises(ValueError, match="no masks and no segmenter"):
        stream.push(frames[0])
    assert stream.frames_seen == 0, "a refused frame is not pushed"


def test_bad_settings():
    with pytest.raises(ValueError, match='precision "f8": expected "f32" or "f16"'):
        vidm.Factorizer(precision="f8")
    with pytest.raises(ValueError, match='inpainter "gan": expected "vidm", "temporal" or "ldm"'):
        vidm.Factorizer(inpainter="gan")
    with pytest.raises(ValueError, match="steps=0: must be at least 1"):
        vidm.Factorizer(steps=0)
    with pytest.raises(ValueError, match="inpainter=temporal: the temporal inpainter uses no weights"):
        vidm.Factorizer(inpainter="temporal", weights="model.safetensors")
    with pytest.raises(ValueError, match="agent_class: expected a class index or a sequence"):
        vidm.Factorizer(agent_class="hand")


def test_engine_failures_are_vidm_errors(tmp_path):
    with pytest.raises(vidm.VidmError, match="/nonexistent/weights.safetensors"):
        vidm.Factorizer(weights="/nonexistent/weights.safetensors")
    corrupt = tmp_path / "corrupt.safetensors"
    corrupt.write_bytes(b"not a safetensors file")
    with pytest.raises(vidm.VidmError, match="corrupt.safetensors"):
        vidm.Factorizer(weights=corrupt)
    with pytest.raises(vidm.VidmError, match="no adapter matches 'no-such-adapter'"):
        vidm.adapter_info("no-such-adapter")
    assert issubclass(vidm.VidmError, Exception) and not issubclass(vidm.VidmError, ValueError)


def test_ldm_runs_its_own_sampling_and_its_weights_need_the_ldm_inpainter(tmp_path):
    """Issue 21: through the library's one builder, the LDM baseline runs CompVis's 50 steps at eta 0
    unless told otherwise (as `vidm factor --inpainter ldm`), and LDM weights under the VIDM
    inpainter are refused before they are loaded."""
    import gzip
    import shutil

    fixture = REPO / "tests" / "fixtures" / "ldm-tiny"
    weights = tmp_path / "model.safetensors"
    with gzip.open(fixture / "model.safetensors.gz") as src, open(weights, "wb") as dst:
        shutil.copyfileobj(src, dst)
    ldm = vidm.Factorizer(inpainter="ldm", weights=weights, config=fixture / "config.yaml", size=64)
    assert "50 DDIM steps, eta 0," in repr(ldm), repr(ldm)
    told = vidm.Factorizer(inpainter="ldm", weights=weights, config=fixture / "config.yaml", size=64, steps=3, eta=0.5)
    assert "3 DDIM steps, eta 0.5," in repr(told), repr(told)
    assert "200 DDIM steps, eta 1," in repr(vidm.Factorizer()), "VIDM's own: the paper's 200 steps at eta 1"
    for config in (None, fixture / "config.yaml"):
        with pytest.raises(ValueError, match="use inpainter=ldm for the single-frame baseline"):
            vidm.Factorizer(weights=weights, config=config)


# --- issue 20: sizes are checked before anything is copied; the host is never aborted -------------


def test_oversized_frames_are_value_errors(factorizer):
    side = 16384  # vidm::limits::MAX_FRAME_SIDE
    wide = np.zeros((4, 1, side + 1, 3), np.uint8)
    with pytest.raises(ValueError, match=rf"frame 0: the image is {side + 1}x1; each side must be at most {side} pixels"):
        factorizer.factorize_clip(wide, np.zeros((4, 1, side + 1), np.uint8))
    with pytest.raises(ValueError, match=rf"mask 0: the image is {side + 1}x1; each side must be at most {side}"):
        factorizer.factorize(np.zeros((4, 1, 16, 3), np.uint8), np.zeros((4, 1, side + 1), bool))
    with pytest.raises(ValueError, match=rf"frame 0: the image is 1x{side + 1}; each side"):
        vidm.Stream(factorizer).push(np.zeros((side + 1, 1, 3), np.uint8), np.zeros((side + 1, 1), np.uint8))


def test_a_huge_array_is_refused_before_it_is_copied(factorizer):
    # 4.8 GB (and 1.6 GB of masks) of zero pages the OS maps only when touched: a copy before the
    # size check would touch (and double) them.
    frames = np.zeros((4, 20000, 20000, 3), np.uint8)
    masks = np.zeros((4, 20000, 20000), bool)
    with pytest.raises(ValueError, match=r"frame 0: the image is 20000x20000; each side must be at most 16384"):
        factorizer.factorize_clip(frames, masks)


def test_segmenter_size_100000_is_a_value_error():
    """Issue 20: seg_size=100000 (144 GB of segmenter input) is refused, not an abort of Python.
    Run in a child interpreter, so that an abort fails this test instead of killing the suite."""
    code = f"""
import numpy as np, vidm
try:
    f = vidm.Factorizer(segmenter={str(SEGMENTER)!r}, seg_size=100000, steps=2)
    f.factorize_clip(np.zeros((4, 30, 40, 3), np.uint8))
    print("no error")
except ValueError as e:
    print("ValueError:", e)
"""
    child = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert child.returncode == 0, f"the interpreter died (rc {child.returncode}):\n{child.stderr[-2000:]}"
    assert child.stdout.startswith("ValueError:") and "100000" in child.stdout, child.stdout + child.stderr
