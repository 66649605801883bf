"""`vidm batch` on Ray Data: a manifest's clips spread over Ray actors, one vidm.Factorizer per actor
(weights loaded, uploaded and recorded once, then reused for every clip the actor gets), each clip
written by the library's batch runner exactly as `vidm batch` writes it (env/, agent/, mask/, grid/,
points.csv under OUT/NAME/, every file atomic; a finished clip skipped, so a rerun resumes).

    python ray_batch.py MANIFEST OUT [--actors 2] [--gpus-per-actor 0] [Factorizer keywords as JSON]
    python ray_batch.py clips.txt /data/factored --settings '{"inpainter": "temporal", "size": 256}'

On one machine `ray.init()` starts a local cluster. On a multi-node cluster (`ray start --head` on one
node, `ray start --address=HEAD:6379` on the others, or a KubeRay cluster), run the same script on
the head node with `RAY_ADDRESS=auto`: every path (the manifest's, OUT) must be on storage all nodes
share (NFS, Lustre), as for `vidm batch`'s Slurm array. `--gpus-per-actor 1` puts each actor on a GPU
of its own (Ray sets CUDA_VISIBLE_DEVICES; vidm picks its adapter among the GPUs it sees, and
VIDM_ADAPTER narrows that on a node with several kinds). A crashed actor is restarted and its clips
retried (max_restarts / max_task_retries -1); a clip that fails on its own is reported, not retried.

Ray or Slurm: the Slurm route (`vidm batch --shard I/N`) splits the manifest statically, one shard
per array task; Ray hands clips to whichever actor is free, so slow clips balance out, and it
restarts a lost worker by itself. Both write the same files.
"""

import argparse
import json
import os
import pathlib

import ray

import vidm


class FactorizeClips:
    """A Ray Data callable class: one Factorizer per actor, the clips of each batch (manifest rows)
    factorized into OUT by the library's batch runner."""

    def __init__(self, manifest: str, out: str, settings: dict):
        self.manifest, self.out = manifest, out
        self.factorizer = vidm.Factorizer(**settings)

    def __call__(self, batch: dict) -> dict:
        crash_drill(self.out)
        lines = [int(line) for line in batch["line"]]
        summary = self.factorizer.factorize_batch(self.manifest, self.out, lines=lines)
        status = {name: "done" for name in summary["done"]}
        status.update({name: "skipped" for name in summary["skipped"]})
        errors = {f["clip"]: f["error"] for f in summary["failed"]}
        status.update({name: "failed" for name in errors})
        names = list(batch["name"])
        return {
            "line": lines,
            "name": names,
            "status": [status[n] for n in names],
            "error": [errors.get(n, "") for n in names],
        }


def crash_drill(out: str) -> None:
    """Fault-tolerance drill (the package's test): with VIDM_RAY_CRASH_ONCE=FILE, the first batch of
    the run kills its worker process, once (FILE records that it did), so Ray must restart the actor
    and retry the batch."""
    marker = os.environ.get("VIDM_RAY_CRASH_ONCE")
    if marker and not os.path.exists(marker):
        pathlib.Path(marker).write_text(f"crashed while writing into {out}\n")
        os._exit(1)


def run(manifest: str, out: str, settings: dict, actors: int = 2, gpus_per_actor: float = 0, clips_per_batch: int = 1) -> list:
    """Every clip of `manifest` into `out`; one row per clip: {line, name, status, error}."""
    clips = vidm.read_manifest(manifest, frames_only=settings.get("segmenter") is not None)
    dataset = ray.data.from_items(clips).map_batches(
        FactorizeClips,
        fn_constructor_args=(str(manifest), str(out), settings),
        batch_size=clips_per_batch,
        concurrency=actors,
        num_gpus=gpus_per_actor,
        max_restarts=-1,  # the actor's options: a crashed worker is restarted ...
        max_task_retries=-1,  # ... and the batch it held retried on it
    )
    return sorted(dataset.take_all(), key=lambda row: row["line"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("manifest")
    parser.add_argument("out")
    parser.add_argument("--actors", type=int, default=2)
    parser.add_argument("--gpus-per-actor", type=float, default=0)
    parser.add_argument("--settings", type=json.loads, default={}, help="vidm.Factorizer keywords as a JSON object")
    args = parser.parse_args()
    ray.init(address=os.environ.get("RAY_ADDRESS"))
    rows = run(args.manifest, args.out, args.settings, args.actors, args.gpus_per_actor)
    for row in rows:
        print(f"{row['name']}: {row['status']}{' (' + row['error'] + ')' if row['error'] else ''}")
    if any(row["status"] == "failed" for row in rows):
        raise SystemExit(f"{sum(row['status'] == 'failed' for row in rows)} of {len(rows)} clips failed")


if __name__ == "__main__":
    main()
