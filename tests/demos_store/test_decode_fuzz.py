"""Property-based fuzzing of decode: damaged input gives EpisodeFormatError, nothing else."""

from __future__ import annotations

import contextlib
import json
import struct
import zlib

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from demos_store import EpisodeFormatError, decode, encode
from demos_store.episode import MAGIC
from demos_store.synthetic import synthetic_episode

BLOB = encode(synthetic_episode(12, obs_dim=5, act_dim=3, seed=7))
HEADER_LEN = struct.unpack_from("<I", BLOB, 12)[0]
HEADER = json.loads(BLOB[24 : 24 + HEADER_LEN])
PAYLOAD = BLOB[24 + HEADER_LEN : -4]
FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def refused(blob: bytes) -> None:
    try:
        decode(blob)
    except EpisodeFormatError as exc:
        assert str(exc)  # every refusal says why
    else:
        raise AssertionError("damaged blob decoded")


def seal(header: object, payload: bytes = PAYLOAD, version: int = 1) -> bytes:
    """A blob with a correct envelope and checksum around arbitrary header/payload content."""
    text = json.dumps(header).encode()
    text += b" " * (-len(text) % 8)
    body = struct.pack("<8sHHIQ", MAGIC, version, 0, len(text), len(payload)) + text + payload
    return body + struct.pack("<I", zlib.crc32(body))


def outcome(blob: bytes) -> None:
    """Valid-looking input may decode or be refused, but only with the typed error."""
    with contextlib.suppress(EpisodeFormatError):
        decode(blob)


@FUZZ
@given(st.integers(0, len(BLOB) - 1))
def test_every_truncation_is_refused(cut: int) -> None:
    refused(BLOB[:cut])


@FUZZ
@given(st.lists(st.integers(0, len(BLOB) * 8 - 1), min_size=1, max_size=8, unique=True))
def test_bit_flips_are_refused(bits: list[int]) -> None:
    damaged = bytearray(BLOB)
    for bit in bits:
        damaged[bit // 8] ^= 1 << (bit % 8)
    refused(bytes(damaged))


@FUZZ
@given(st.binary(max_size=4096))
def test_garbage_is_refused(data: bytes) -> None:
    refused(data)


@FUZZ
@given(st.binary(max_size=2048))
def test_garbage_after_a_valid_magic_is_refused(data: bytes) -> None:
    refused(MAGIC + data)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=20,
)


@FUZZ
@given(json_values)
def test_sealed_garbage_headers_are_refused(header: object) -> None:
    refused(seal(header))


@FUZZ
@given(st.sampled_from(sorted(HEADER["meta"])), json_values)
def test_sealed_random_metadata_values(key: str, value: object) -> None:
    header = json.loads(json.dumps(HEADER))
    header["meta"][key] = value
    outcome(seal(header))


@FUZZ
@given(
    st.sampled_from(sorted(HEADER["arrays"])),
    st.sampled_from(["dtype", "shape", "offset"]),
    json_values | st.lists(st.integers(-5, 2**40), max_size=3),
)
def test_sealed_random_array_specs(name: str, field: str, value: object) -> None:
    header = json.loads(json.dumps(HEADER))
    header["arrays"][name][field] = value
    outcome(seal(header))


@FUZZ
@given(st.binary(min_size=len(PAYLOAD), max_size=len(PAYLOAD)))
def test_sealed_random_payload(payload: bytes) -> None:
    outcome(seal(HEADER, payload))  # NaNs, bad labels, bad bools: refused; else valid
