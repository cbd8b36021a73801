"""The Episode contract and its wire format, as the twin and trainer will use them."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from demos_store import Episode, EpisodeFormatError, decode, encode
from demos_store.episode import MAGIC
from demos_store.synthetic import synthetic_episode


def test_round_trip_is_exact(episode: Episode) -> None:
    blob = encode(episode)
    back = decode(blob)
    assert back == episode
    assert encode(back) == blob  # deterministic bytes: the same on disk and on the wire
    assert back.observations.dtype == np.float32 and back.observations.shape == (41, 24)
    assert back.mj_state.dtype == np.float64 and back.labels.dtype == np.int8
    assert back.observations.flags.writeable  # decoded arrays are the caller's to modify


def test_blob_is_self_describing_little_endian(episode: Episode) -> None:
    blob = encode(episode)
    assert blob[:8] == MAGIC
    version, flags, header_len, payload_len = struct.unpack_from("<HHIQ", blob, 8)
    assert (version, flags) == (1, 0)
    assert len(blob) == 24 + header_len + payload_len + 4
    assert b'"observations":{"dtype":"<f4","shape":[41,24]' in blob[24 : 24 + header_len]


def test_defaults_and_derived_fields() -> None:
    ep = synthetic_episode(10, seed=3)
    assert len(ep.id) == 32 and ep.status == "pending" and ep.schema_version == 1
    assert ep.return_ == pytest.approx(float(ep.rewards.astype(np.float64).sum()))
    assert ep.n_steps == 10
    np.testing.assert_array_equal(ep.next_observations, ep.observations[1:])
    assert ep.meta()["return"] == ep.return_


def test_inputs_are_coerced_to_contract_dtypes() -> None:
    ep = synthetic_episode(5)
    coerced = Episode(
        **{
            k: v.astype(np.float64) if v.dtype.kind == "f" else v.tolist()
            for k, v in ep.arrays().items()
        },
        mode="av",
    )
    assert coerced.observations.dtype == np.float32
    assert coerced.labels.dtype == np.int8 and coerced.terminations.dtype == np.bool_


def _arrays(steps: int = 5, **override: object) -> dict:
    arrays = synthetic_episode(steps).arrays()
    arrays.update(override)
    return arrays


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"observations": np.zeros((5, 24), np.float32)}, "expected T\\+1"),
        ({"rewards": np.zeros(4, np.float32)}, "rewards has 4 rows"),
        ({"actions": np.full((5, 6), 1.5, np.float32)}, "outside \\[-1, 1\\]"),
        ({"observations": np.full((6, 24), np.nan, np.float32)}, "NaN or infinity"),
        ({"mj_state": np.full((5, 7), np.inf)}, "NaN or infinity"),
        ({"labels": np.full(5, 7, np.int8)}, "labels contain \\[7\\]"),
        ({"input_latency": np.full(5, -1, np.float32)}, "negative"),
        ({"terminations": np.array([1, 0, 0, 0, 1], bool)}, "before the last step"),
        ({"actions": np.zeros((0, 6)), "observations": np.zeros((1, 24))}, "at least one step"),
        ({"wall_time": np.zeros((5, 2))}, "wall_time must have 1 dimensions"),
        ({"observations": "not numbers"}, "cannot be read"),
    ],
)
def test_invalid_arrays_are_refused_with_a_reason(override: dict, message: str) -> None:
    with pytest.raises(EpisodeFormatError, match=message):
        Episode(**_arrays(**override), mode="vr", return_=0.0)


@pytest.mark.parametrize(
    ("meta", "message"),
    [
        ({"mode": "sim"}, "'mode'='sim'"),
        ({"status": "maybe"}, "'status'"),
        ({"id": "../etc/passwd"}, "not a valid id"),
        ({"fault_id": "a b"}, "not a valid id"),
        ({"success": 1}, "'success' must be true or false"),
        ({"schema_version": 99}, "schema version 99 is not supported"),
        ({"return_": 123.0}, "does not match the sum of rewards"),
        ({"created_at": float("nan")}, "finite number"),
        ({"extra": {"x": object()}}, "not plain JSON"),
        ({"operator": 7}, "'operator' must be a string"),
    ],
)
def test_invalid_metadata_is_refused_with_a_reason(meta: dict, message: str) -> None:
    with pytest.raises(EpisodeFormatError, match=message):
        synthetic_episode(5, **meta)


def test_encode_revalidates_a_mutated_episode(episode: Episode) -> None:
    episode.mode = "teleport"
    with pytest.raises(EpisodeFormatError, match="mode"):
        encode(episode)


def test_error_is_a_value_error(episode: Episode) -> None:
    with pytest.raises(ValueError):
        decode(encode(episode)[:-1])


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda b: b[:100], "truncated"),
        (lambda b: b + b"x", "trailing bytes"),
        (lambda b: b"\0" + b[1:], "bad magic"),
        (lambda b: b[:-1] + bytes([b[-1] ^ 1]), "checksum mismatch"),
        (lambda b: b[:8] + struct.pack("<H", 9) + b[10:], "format version 9"),
        (lambda b: b"", "truncated episode: 0 bytes"),
    ],
)
def test_damaged_blobs_say_what_is_wrong(episode: Episode, mutate, message: str) -> None:
    with pytest.raises(EpisodeFormatError, match=message):
        decode(mutate(encode(episode)))


def test_decode_refuses_non_bytes() -> None:
    with pytest.raises(EpisodeFormatError):
        decode("not bytes")  # type: ignore[arg-type]
