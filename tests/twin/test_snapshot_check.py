"""A snapshot read from bytes is checked field by field; each refusal names the field and range."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest

import twin
from tests.security.hostile_files import GIB, with_zero_member
from twin.env_config import MAX_PART_SLOTS, OPTION_RANGES, EnvConfig, EnvConfigError
from twin.snapshot import Snapshot, SnapshotError


@pytest.fixture(scope="module")
def blob() -> bytes:
    env = twin.BinPickingEnv(fill_cache_dir=None, pool_size=1, parts="shifting_rod:3")
    env.reset(seed=0)
    snap = env.snapshot()
    snap.arrays["cloud"] = np.zeros((10, 3), np.float32)
    snap.meta["perception"] = {"estimates": [{"class": "shifting_rod", "confidence": 0.9}]}
    return snap.to_bytes()


def _with(blob: bytes, **changes) -> bytes:
    snap = Snapshot.from_bytes(blob)
    for key, value in changes.items():
        if key in snap.config:
            snap.config[key] = value
        else:
            setattr(snap, key, value)
    return snap.to_bytes()


def _with_header(blob: bytes, **fields) -> bytes:
    """The blob with raw header fields replaced (bypassing Snapshot's own types)."""
    src = zipfile.ZipFile(io.BytesIO(blob))
    header = json.loads(bytes(np.load(io.BytesIO(src.read("header.npy")))).decode())
    header.update(fields)
    buf = io.BytesIO()
    arrays = {i.filename[:-4]: np.load(io.BytesIO(src.read(i))) for i in src.infolist()}
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), np.uint8)
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def test_a_real_snapshot_passes_and_round_trips(blob):
    snap = Snapshot.from_bytes(blob)
    assert snap.fill_qpos.shape == (3, 7)
    assert Snapshot.from_bytes(snap.to_bytes()).config == snap.config


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"control_dt": 1e-9}, r"control_dt must be a number in \[0.001, 1\]"),
        ({"max_steps": 10**12}, r"max_steps must be an integer in \[1, 100000\]"),
        ({"max_steps": 200.5}, "max_steps must be an integer"),
        ({"pool_size": 100_000}, r"pool_size must be an integer in \[1, 4096\]"),
        ({"pool_size": True}, "pool_size must be an integer"),
        ({"collision_penalty": float("nan")}, "collision_penalty"),
        ({"pose_noise_position": 5.0}, "pose_noise_position"),
        ({"fill_qpos": np.zeros(21)}, "fill_qpos must be 3×7"),
        ({"fill_qpos": np.full((3, 7), np.inf)}, "fill_qpos holds NaN or infinite"),
        ({"fill_in_bin": np.ones((3, 1), bool)}, "fill_in_bin must be 3"),
        ({"mj_state": np.zeros((2, 2))}, "mj_state must be 1-D"),
        ({"tcp_quaternion": np.zeros(3)}, "tcp_quaternion must be 4"),
        ({"target": 3}, r"target must be a part slot in \[0, 2\]"),
        ({"arrays": {"cloud": np.zeros(9)}}, "cloud must be N×3"),
        ({"arrays": {"estimate_poses": np.zeros((2, 3, 3))}}, "estimate_poses must be N×4×4"),
        ({"meta": {"perception": {"estimates": [{"confidence": "high"}]}}}, "confidence"),
        ({"meta": {"estimates": "all of them"}}, "meta.estimates must be a list"),
    ],
)
def test_out_of_range_fields_are_refused_naming_the_field(blob, changes, match):
    with pytest.raises(SnapshotError, match=match):
        Snapshot.from_bytes(_with(blob, **changes))


def test_too_many_part_slots_are_refused_before_any_env_is_built(blob):
    snap = Snapshot.from_bytes(blob)
    snap.config["scene"]["parts"] = ["shifting_rod"] * (MAX_PART_SLOTS + 1)
    with pytest.raises(SnapshotError, match=f"1..{MAX_PART_SLOTS} part slots"):
        Snapshot.from_bytes(snap.to_bytes())


@pytest.mark.parametrize(
    "fields, match",
    [
        ({"version": 99}, "version 99 is not supported"),
        ({"target": True}, "target must be an integer"),
        ({"step": -1}, "step must be an integer"),
        ({"fill_seed": "7"}, "fill_seed must be an integer"),
        ({"dense_reward": 1}, "dense_reward must be true or false"),
        ({"last_potential": 1e300}, "last_potential must be a number"),
        ({"config": []}, "config must be a JSON object"),
        ({"meta": [1]}, "meta must be a JSON object"),
        ({"extra_arrays": ["../x"]}, "extra_arrays names"),
        ({"extra_arrays": ["missing"]}, "lacks it"),
    ],
)
def test_header_fields_are_type_checked(blob, fields, match):
    with pytest.raises(SnapshotError, match=match):
        Snapshot.from_bytes(_with_header(blob, **fields))


@pytest.mark.slow  # seconds of training/allocation: make test, not test-fast
def test_a_1_gib_member_is_refused_without_inflating_it(blob):
    with pytest.raises(SnapshotError, match=r"member 'mj_state'.*1,073\.7 MB"):
        Snapshot.from_bytes(with_zero_member(blob, "mj_state", GIB))


def test_env_config_ranges_hold_for_every_option():
    for name, allowed in OPTION_RANGES.items():
        assert name in EnvConfig.__dataclass_fields__, name
        too_big = allowed.hi * 2 + 1 if allowed.hi < 2**62 else 2**64
        with pytest.raises(EnvConfigError, match=name):
            EnvConfig(**{name: int(too_big) if allowed.integer else float(too_big)})
    EnvConfig(pool_size=np.int64(8), control_dt=np.float32(0.04))  # numpy numbers are numbers
