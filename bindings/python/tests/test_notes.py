"""The library's notes reach `logging` under "vidm" and never stderr; `schedules=` picks the schedules
and `Factorizer.built` says what building took. Each case runs in a fresh interpreter with a cache
folder of its own, so the corrupt table it plants is the first that process reads."""

import json
import os
import pathlib
import subprocess
import sys

import pytest

SCRIPT = r"""
import json, logging, sys
import vidm
records = []
class Keep(logging.Handler):
    def emit(self, record):
        records.append([record.name, record.levelname, record.getMessage()])
if sys.argv[1] == "handler":
    logging.getLogger("vidm").addHandler(Keep())
    logging.getLogger("vidm").setLevel(logging.WARNING)
schedules = sys.argv[2] if len(sys.argv) > 2 else None
f = vidm.Factorizer(steps=1, schedules=schedules)
print(json.dumps({"records": records, "built": f.built}))
"""


def run(tmp_path: pathlib.Path, *args: str) -> tuple[dict, str, str]:
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"))
    # Mesa's compiled pipelines stay where they were (a cold compile costs tens of seconds).
    env.setdefault("MESA_SHADER_CACHE_DIR", os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"))
    env.pop("VIDM_SCHEDULE", None)
    table = pathlib.Path(
        subprocess.run(
            [sys.executable, "-c", "import vidm; print(vidm.adapter_info()['schedule_cache'])"],
            env=env, check=True, capture_output=True, text=True,
        ).stdout.strip()
    )
    table.parent.mkdir(parents=True, exist_ok=True)
    table.write_text("not json")
    out = subprocess.run([sys.executable, "-c", SCRIPT, *args], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout), out.stderr, str(table)


def test_a_corrupt_table_is_a_logging_warning_not_stderr(tmp_path):
    result, stderr, _ = run(tmp_path, "silent")
    assert stderr == ""
    assert result["records"] == []
    result, stderr, table = run(tmp_path, "handler")
    assert stderr == ""
    (name, level, message), = result["records"]
    assert name.startswith("vidm") and level == "WARNING", result
    assert message.startswith(f"ignoring the schedule cache {table}: not a schedule cache"), message
    built = result["built"]
    assert 0 < built["warm_up_ms"] <= built["total_ms"] and built["tuned"] is None, built


def test_schedules_tune_times_at_build_and_saves_the_table(tmp_path):
    result, stderr, table = run(tmp_path, "silent", "tune:5")
    assert stderr == ""
    tuned = result["built"]["tuned"]
    assert tuned["measured"] > 0 and tuned["saved"] == table, tuned
    assert '"choices"' in pathlib.Path(table).read_text()


def test_a_bad_schedules_spec_is_a_value_error():
    import vidm

    with pytest.raises(ValueError, match="schedules 'fast': expected cached, default, tune"):
        vidm.Factorizer(steps=1, schedules="fast")


BYTES = r"""
import hashlib, json, pathlib, sys
import numpy as np
from PIL import Image
import vidm
example = vidm.bundled_example()
read = lambda folder, mode: np.stack([np.asarray(Image.open(p).convert(mode)) for p in sorted(pathlib.Path(folder).glob("*.png"))])
frames, masks = read(example["frames"], "RGB"), read(example["masks"], "L")
f = vidm.Factorizer(steps=1, seed=5, schedules=sys.argv[1])
results = {"one": [f.factorize(frames, masks)], "clip": f.factorize_clip(frames, masks)}
stream = vidm.Stream(f, fps=30.0)
results["stream"] = [stream.push(frame, mask) for frame, mask in zip(frames, masks)]
out = {k: hashlib.sha256(b"".join(r.env.tobytes() + r.alpha.tobytes() for r in rs)).hexdigest() for k, rs in results.items()}
out["tables"] = sorted({f.built["schedule_table"]} | {r.schedule_table for rs in results.values() for r in rs})
print(json.dumps(out))
"""


@pytest.mark.parity
def test_a_tuned_process_and_a_default_one_give_the_same_bytes(tmp_path):
    """The bundled example, a clip call and a stream push: in a process that tunes a table at build
    and one on every default, byte for byte (`tests/integration/vidm_cli.rs` checks a later process reads the table)."""
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"))
    env.setdefault("MESA_SHADER_CACHE_DIR", os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"))
    env.pop("VIDM_SCHEDULE", None)

    def run(schedules: str) -> dict:
        out = subprocess.run([sys.executable, "-c", BYTES, schedules], env=env, capture_output=True, text=True)
        assert out.returncode == 0 and out.stderr == "", out.stderr
        return json.loads(out.stdout)

    tuned, defaults = run("tune:3"), run("default")
    assert len(tuned["tables"]) == 1 and tuned["tables"] != ["defaults"], "one tuned table for the build and every result"
    assert defaults["tables"] == ["defaults"], defaults
    for kind in ("one", "clip", "stream"):
        assert tuned[kind] == defaults[kind], kind
