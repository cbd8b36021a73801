"""twin.npz: an npz is read only after its directory and every member's header are checked."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.security.hostile_files import npy_header
from twin.npz import NpzError, read_npz

CAPS = {"max_member_bytes": 1_000_000, "max_total_bytes": 2_000_000}


def _npz(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _zip(members: dict[str, bytes], method=zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", method) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def test_arrays_read_back_exactly_and_writable():
    arrays = {
        "a": np.arange(12.0).reshape(3, 4),
        "b": np.asfortranarray(np.arange(6, dtype=np.int16).reshape(2, 3)),
        "c": np.array([True, False]),
        "empty": np.zeros((0, 3)),
        "scalar": np.float32(3.5),
    }
    out = read_npz(_npz(**arrays), **CAPS)
    assert sorted(out) == sorted(arrays)
    for name, arr in arrays.items():
        np.testing.assert_array_equal(out[name], arr)
        assert out[name].dtype == arr.dtype
    out["a"][0, 0] = 7.0  # restored fills are written to


def test_a_member_over_the_cap_is_refused_from_its_header():
    with pytest.raises(NpzError, match=r"member 'big'.*at most 1\.0 MB"):
        read_npz(_npz(big=np.zeros(200_000)), **CAPS)


def test_members_over_the_total_cap_are_refused():
    arrays = {f"m{i}": np.zeros(100_000) for i in range(3)}  # 0.8 MB each, 2.4 MB together
    with pytest.raises(NpzError, match="together"):
        read_npz(_npz(**arrays), **CAPS)


def test_a_header_that_lies_about_its_size_is_refused():
    data = _zip({"x.npy": npy_header((1000,)) + bytes(8)})
    with pytest.raises(NpzError, match="declares 8,000 bytes of data but its zip entry holds 8"):
        read_npz(data, **CAPS)


@pytest.mark.parametrize("descr", ["|O", "<U4", "|V8", [("a", "<f8")]])
def test_object_string_and_structured_dtypes_are_refused(descr):
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": descr, "fortran_order": False, "shape": (1,)}
    )
    with pytest.raises(NpzError, match=r"only numeric arrays|not a readable"):
        read_npz(_zip({"x.npy": buf.getvalue() + bytes(16)}), **CAPS)


def test_pickled_object_arrays_are_refused():
    with pytest.raises(NpzError, match="only numeric"):
        read_npz(_npz(x=np.array([{"a": 1}], dtype=object)), **CAPS)


def test_zip_oddities_are_refused():
    with pytest.raises(NpzError, match=r"top-level \.npy"):
        read_npz(_zip({"dir/x.npy": b""}), **CAPS)
    with pytest.raises(NpzError, match=r"top-level \.npy"):
        read_npz(_zip({"x.txt": b"hello"}), **CAPS)
    many = _zip({f"m{i}.npy": b"" for i in range(65)})
    with pytest.raises(NpzError, match="at most 64"):
        read_npz(many, **CAPS)
    with pytest.raises(NpzError, match="not a readable npz"):
        read_npz(b"not a zip at all", **CAPS)


def test_a_corrupted_member_is_an_npz_error():
    data = bytearray(_npz(a=np.arange(1000.0)))
    data[60:70] = b"\xff" * 10  # inside the deflate stream
    with pytest.raises(NpzError):
        read_npz(bytes(data), **CAPS)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 400), st.binary(min_size=1, max_size=6))
def test_mutated_npz_files_give_arrays_or_an_npz_error(at, junk):
    base = _npz(a=np.arange(20.0), header=np.frombuffer(b'{"v": 1}', np.uint8))
    data = base[:at] + junk + base[at + len(junk) :]
    try:
        out = read_npz(data, **CAPS)
    except NpzError:
        return
    assert all(
        isinstance(v, np.ndarray) and v.nbytes <= CAPS["max_member_bytes"] for v in out.values()
    )
