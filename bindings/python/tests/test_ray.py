"""Issue 23: the Ray Data route (bindings/python/examples/ray_batch.py) on a local Ray cluster of 2 CPUs
writes the same files as `vidm batch` on the same manifest, byte for byte, with the temporal baseline
and with the bundled model; a worker killed mid-run is restarted by Ray and the run still completes;
a rerun skips every finished clip. Skipped where Ray is not installed, unless VIDM_REQUIRE_RAY=1
(CI installs it into one of its venvs)."""

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO, write_clip

if os.environ.get("VIDM_REQUIRE_RAY") == "1":
    import ray
else:
    ray = pytest.importorskip("ray")

EXAMPLES = REPO / "bindings" / "python" / "examples"
ORDERS = {"kitchen-a": [0, 1, 2, 3], "kitchen-b": [3, 2, 1, 0, 1], "kitchen-c": [1, 1, 2, 3, 0, 2]}


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A local Ray cluster whose workers import the example and run its crash drill once."""
    marker = tmp_path_factory.mktemp("ray") / "crashed"
    saved = {k: os.environ.get(k) for k in ("PYTHONPATH", "VIDM_RAY_CRASH_ONCE", "RAY_USAGE_STATS_ENABLED")}
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(EXAMPLES), saved["PYTHONPATH"]]))
    os.environ["VIDM_RAY_CRASH_ONCE"] = str(marker)
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    sys.path.insert(0, str(EXAMPLES))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    import ray_batch

    yield ray_batch, marker
    ray.shutdown()
    sys.path.remove(str(EXAMPLES))
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture(scope="module")
def manifest(clip, tmp_path_factory) -> pathlib.Path:
    frames, masks = clip
    root = tmp_path_factory.mktemp("clips")
    lines = ["# three clips of the bundled example's frames in different orders"]
    for name, order in ORDERS.items():
        raw, mask_dir = write_clip(root / name, frames[order], masks[order])
        lines.append(f"{raw.relative_to(root)}\t{mask_dir.relative_to(root)}\t{name}")
    path = root / "clips.txt"
    path.write_text("\n".join(lines) + "\n")
    return path


def clip_files(out: pathlib.Path, name: str) -> dict:
    folder = out / name
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(
    "settings, flags",
    [
        ({"inpainter": "temporal", "size": 64}, ["--inpainter", "temporal", "--size", "64"]),
        ("bundled", None),
    ],
    ids=["temporal", "bundled-model"],
)
def test_ray_data_writes_what_vidm_batch_writes(cluster, manifest, vidm_bin, example, tmp_path, settings, flags):
    ray_batch, marker = cluster
    if settings == "bundled":
        settings = {"weights": example["weights"], "config": example["config"], "steps": 2, "seed": 5}
        flags = ["--weights", example["weights"], "--config", example["config"], "--steps", "2", "--seed", "5"]
    rows = ray_batch.run(str(manifest), str(tmp_path / "ray"), settings, actors=2)
    assert [(r["name"], r["status"], r["error"]) for r in rows] == [(n, "done", "") for n in ORDERS], rows
    assert marker.exists(), "the first run's crash drill killed a worker (Ray restarted it and retried the batch)"

    subprocess.run([vidm_bin, "batch", "--manifest", manifest, "--out", tmp_path / "cli", *flags], check=True, capture_output=True)
    for name, order in ORDERS.items():
        ours, theirs = clip_files(tmp_path / "ray", name), clip_files(tmp_path / "cli", name)
        assert sorted(ours) == sorted(theirs), f"{name}: the files differ"
        assert len([f for f in ours if f.startswith("env/")]) == len(order)
        for f in ours:
            assert ours[f] == theirs[f], f"{name}/{f} differs from vidm batch's"

    again = ray_batch.run(str(manifest), str(tmp_path / "ray"), settings, actors=2)
    assert [r["status"] for r in again] == ["skipped"] * len(ORDERS), "a rerun skips the finished clips"


def test_a_bad_clip_is_reported_and_the_others_run(cluster, manifest, tmp_path):
    ray_batch, _ = cluster
    # Beside the manifest: its lines' paths are relative to its folder.
    bad = manifest.parent / "with-a-missing-clip.txt"
    bad.write_text(manifest.read_text() + "missing\tmissing\tgone\n")
    rows = ray_batch.run(str(bad), str(tmp_path / "out"), {"inpainter": "temporal", "size": 64}, actors=2)
    status = {r["name"]: (r["status"], r["error"]) for r in rows}
    gone, error = status.pop("gone")
    assert gone == "failed" and "missing" in error, error
    assert all(s == ("done", "") for s in status.values()), status
    assert np.all([(tmp_path / "out" / n / "points.csv").exists() for n in ORDERS])
