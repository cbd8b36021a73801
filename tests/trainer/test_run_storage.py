"""RunStorage's file sets: a reader sees a whole checkpoint or the one before, never a mix."""

from __future__ import annotations

import json

from trainer.run_storage import MANIFEST, RunStorage

FIRST = {"checkpoint.safetensors": b"weights 1", "checkpoint.json": b'{"num_timesteps": 1024}'}
SECOND = {"checkpoint.safetensors": b"weights 2", "checkpoint.json": b'{"num_timesteps": 2048}'}


def test_a_written_set_reads_back_whole(tmp_path):
    store = RunStorage(tmp_path)
    assert store.read_set("rl/seed-0/ray-checkpoint") is None  # nothing written yet
    store.write_set("rl/seed-0/ray-checkpoint", FIRST)
    store.write_set("rl/seed-0/ray-checkpoint", SECOND)
    assert store.read_set("rl/seed-0/ray-checkpoint") == SECOND


def test_a_writer_killed_before_the_manifest_leaves_the_previous_set(tmp_path):
    """The driver that ships checkpoints may die between two files of a set."""
    store = RunStorage(tmp_path)
    store.write_set("ck", FIRST)
    manifest = json.loads(store.read(f"ck/{MANIFEST}"))
    other = "b" if manifest["slot"] == "a" else "a"
    store.write(f"ck/{other}/checkpoint.safetensors", SECOND["checkpoint.safetensors"])  # killed
    assert store.read_set("ck") == FIRST
    store.write_set("ck", SECOND)  # the next writer completes it
    assert store.read_set("ck") == SECOND


def test_a_set_whose_files_no_longer_match_is_refused(tmp_path):
    store = RunStorage(tmp_path)
    store.write_set("ck", FIRST)
    slot = json.loads(store.read(f"ck/{MANIFEST}"))["slot"]
    store.write(f"ck/{slot}/checkpoint.json", b'{"num_timesteps": 9}')
    assert store.read_set("ck") is None
    store.write(f"ck/{MANIFEST}", b"not json")
    assert store.read_set("ck") is None
    store.write(f"ck/{MANIFEST}", b'{"slot": "../x", "files": {}}')
    assert store.read_set("ck") is None
