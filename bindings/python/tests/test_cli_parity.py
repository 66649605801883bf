"""The bundled model through the package equals `vidm factor` on the same inputs and seed, pixel for
pixel: a whole clip, one target, and a stream (a longer clip at an fps, whose context frames are
the stream's)."""

import numpy as np
import pytest

import vidm
from conftest import assert_same, run_factor, write_clip


@pytest.fixture(scope="module")
def cli(vidm_bin, example, tmp_path_factory):
    """`vidm factor` on the bundled example's clip."""
    out = tmp_path_factory.mktemp("cli") / "out"
    return run_factor(vidm_bin, example, out, "--frames", example["frames"], "--masks", example["masks"])


@pytest.mark.parity
def test_factorize_clip_matches_the_cli(cli, clip, factorizer):
    frames, masks = clip
    results = factorizer.factorize_clip(frames, masks)
    assert [r.frame for r in results] == [0, 1, 2, 3]
    assert len(cli) == len(results)
    for r, c in zip(results, cli):
        assert_same(r, c, f"frame {r.frame}")
    assert any((r.env != frames[r.frame][:64, :64]).any() for r in results)
    assert all(r.point is not None for r in results), "the example's masks are not empty"


@pytest.mark.parity
def test_factorize_one_target_matches_the_cli(cli, clip, factorizer):
    frames, masks = clip
    r = factorizer.factorize(frames, masks.astype(bool), target=1)
    assert r.frame == 1 and r.order == [0, 2, 3, 1], "a clip of one sample: the demo's rotation"
    assert_same(r, cli[1], "target 1")
    last = factorizer.factorize(frames, masks)
    assert last.frame == 3
    assert_same(last, cli[3], "target -1")
    t = last.timings
    assert set(t) == {"preprocess", "segment", "encode", "sample", "decode"}
    assert t["segment"] == 0 and all(t[k] > 0 for k in ("preprocess", "encode", "sample", "decode")), t


@pytest.mark.parity
def test_stream_matches_the_cli_on_a_video(vidm_bin, example, clip, factorizer, tmp_path):
    frames, masks = clip
    # Five frames at 2.8 fps: context 2 frames apart, frame 0 standing in before the start.
    order = [0, 1, 2, 3, 2]
    video, video_masks = frames[order], masks[order]
    frames_dir, masks_dir = write_clip(tmp_path / "clip", video, video_masks)
    cli = run_factor(vidm_bin, example, tmp_path / "out", "--frames", frames_dir, "--masks", masks_dir, fps=2.8)
    stream = vidm.Stream(factorizer, fps=2.8)
    assert (stream.gap, stream.capacity) == (2, 7)
    for i, (frame, mask) in enumerate(zip(video, video_masks)):
        r = stream.push(frame, mask)
        assert r.frame == i and r.order == [max(i - 6, 0), max(i - 4, 0), max(i - 2, 0), i]
        assert_same(r, cli[i], f"stream frame {i}")
        assert r.timings["sample"] > 0
    assert stream.frames_seen == 5


def test_results_are_new_arrays(clip, factorizer):
    frames, masks = (a.copy() for a in clip)
    r = factorizer.factorize(frames, masks)
    env, kept = r.env, r.env.copy()
    assert env.dtype == np.uint8 and env.shape == (64, 64, 3) and env.flags.c_contiguous and env.flags.writeable
    assert r.alpha.shape == r.mask.shape == (64, 64) and r.alpha.dtype == r.mask.dtype == np.uint8
    assert not np.shares_memory(env, frames) and not np.shares_memory(r.alpha, masks)
    frames[:] = 0  # the inputs were copied in: changing them afterwards changes no result
    assert (r.env == kept).all()
