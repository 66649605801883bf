"""masks=None with a segmenter: the frames are segmented as `vidm factor --segmenter` does, and the
results are the CLI's pixel for pixel (a reduced-width DeepLabV3 fixture with random weights)."""

import pytest

import vidm
from conftest import REPO, SEED, STEPS, assert_same, run_factor

SEGMENTER = REPO / "tests/fixtures/deeplab/resnet101-reduced.pth"  # 2 classes: agent class 1
SEG_SIZE = 48


@pytest.mark.parity
def test_segmented_clip_matches_the_cli(vidm_bin, example, clip, tmp_path):
    frames, _ = clip
    f = vidm.Factorizer(segmenter=SEGMENTER, seg_size=SEG_SIZE, steps=STEPS, seed=SEED)
    results = f.factorize_clip(frames)
    assert results[0].timings["segment"] > 0
    segmenter = ["--segmenter", SEGMENTER, "--seg-size", str(SEG_SIZE)]
    cli = run_factor(vidm_bin, example, tmp_path / "out", "--frames", example["frames"], *segmenter)
    assert len(results) == len(cli), f"{len(results)} results vs the CLI's {len(cli)} frames"
    for r, c in zip(results, cli):  # zip(strict=True) is Python >= 3.10; the package supports 3.9
        assert_same(r, c, f"segmented frame {r.frame}")
    stream = vidm.Stream(f, fps=30.0)
    assert stream.push(frames[0]).timings["segment"] > 0


def test_segmenter_errors():
    with pytest.raises(vidm.VidmError, match="whole-module.pth"):
        vidm.Factorizer(segmenter=REPO / "tests/fixtures/deeplab/whole-module.pth")
    with pytest.raises(ValueError, match="agent_class=5: .*resnet101-reduced.pth has classes 0..1"):
        vidm.Factorizer(segmenter=SEGMENTER, agent_class=[5])
    with pytest.raises(ValueError, match="seg_size=0"):
        vidm.Factorizer(segmenter=SEGMENTER, seg_size=0)
