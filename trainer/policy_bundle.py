"""The wire form of a policy version: its data files in one zip, signed by the trainer service.

A bundle is an uncompressed zip holding exactly::

    policy.safetensors  policy.json  config.yaml  metrics.json  meta.json   (see trainer.policies)
    signature.json      {"alg": "ed25519", "key_id": "<16 hex>", "signature": "<base64>"}

The signature covers `manifest(files)`: a format line and, for each of the five files in that
order, its name and SHA-256. `unpack` checks, before it parses anything: the blob's size; that
its zip directory holds at most 16 entries (read from the end record before `zipfile` builds
one object per entry); that every member is one of those names (a `policy.zip`, a pickle or any
other member is refused), stored uncompressed (so a member's declared size is its real size: no
zip bomb) and within its size limit; and that the signature verifies under the trusted public
key. Only then are the files handed on; `PolicyBundleError` / `PolicySignatureError` otherwise.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import io
import json
import re
import struct
import zipfile
from typing import Any

from trainer import signing
from trainer.policy_errors import PolicyBundleError, PolicySignatureError
from trainer.policy_info import check_version

MANIFEST_FORMAT = "avstudio-policy-bundle/1"
SIGNATURE_FILE = "signature.json"
MiB = 1024 * 1024
LIMITS = {  # bytes per member
    "policy.safetensors": 256 * MiB,
    "policy.json": 8 * MiB,
    "config.yaml": 1 * MiB,
    "metrics.json": 32 * MiB,
    "meta.json": 1 * MiB,
}
FILES = tuple(LIMITS)
SIGNATURE_LIMIT = 4096
MAX_BUNDLE_BYTES = sum(LIMITS.values()) + SIGNATURE_LIMIT + MiB  # + zip headers
MAX_MEMBERS = 16  # six are needed; a directory of thousands is refused before it is parsed
_EOCD = struct.Struct("<4s4H2LH")  # zip's end of central directory record
_EOCD_SIG = b"PK\x05\x06"
CODE_SUFFIXES = (".zip", ".pkl", ".pickle", ".pt", ".pth", ".bin", ".npy", ".npz", ".py")


def manifest(files: dict[str, bytes]) -> bytes:
    """The bytes a bundle's signature covers."""
    lines = [MANIFEST_FORMAT]
    lines += [f"{name} {hashlib.sha256(files[name]).hexdigest()}" for name in FILES]
    return ("\n".join(lines) + "\n").encode()


def pack(files: dict[str, bytes], signing_key: bytes) -> bytes:
    """A signed bundle of the five files (`signing_key`: the raw Ed25519 private key)."""
    missing = [name for name in FILES if name not in files]
    if missing:
        raise PolicyBundleError(f"a bundle needs {missing}")
    signature = {
        "alg": "ed25519",
        "key_id": signing.key_id(signing.public_key_of(signing_key)),
        "signature": base64.b64encode(signing.sign(manifest(files), signing_key)).decode(),
    }
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as archive:
        for name in FILES:
            archive.writestr(name, files[name])
        archive.writestr(SIGNATURE_FILE, json.dumps(signature))
    return out.getvalue()


def _check_directory(data: bytes) -> None:
    """Refuse a zip whose central directory is big before `zipfile` parses all of it: found
    the way `zipfile` finds it, at most `MAX_MEMBERS` entries, no Zip64."""
    end = len(data) - _EOCD.size
    if not (end >= 0 and data[end : end + 4] == _EOCD_SIG and data[-2:] == b"\0\0"):
        end = data.rfind(_EOCD_SIG, max(0, len(data) - _EOCD.size - 0xFFFF))
    if end < 0 or end + _EOCD.size > len(data):
        raise PolicyBundleError("not a policy bundle: no zip directory")
    _, _, _, _, entries, size, _, _ = _EOCD.unpack_from(data, end)
    if data[max(0, end - 20) : max(0, end - 20) + 4] == b"PK\x06\x07" or entries > MAX_MEMBERS:
        raise PolicyBundleError(f"policy bundle refused: more than {MAX_MEMBERS} members")
    if size > MAX_MEMBERS * 1024:
        raise PolicyBundleError("policy bundle refused: its zip directory is too large")


def _members(archive: zipfile.ZipFile) -> dict[str, zipfile.ZipInfo]:
    """Every member by name, after the checks that need no reading."""
    infos = archive.infolist()
    names = [i.filename for i in infos]
    if len(set(names)) != len(names):
        raise PolicyBundleError("policy bundle refused: a member name appears twice")
    for name in names:
        if name.lower().endswith(CODE_SUFFIXES):
            raise PolicyBundleError(
                f"policy bundle refused: it carries {name!r}, a format that can hold code "
                "(pickle); bundles carry policy.safetensors (an old trainer service? update it)"
            )
        if name not in LIMITS and name != SIGNATURE_FILE:
            raise PolicyBundleError(f"policy bundle refused: unexpected member {name!r}")
    missing = [name for name in FILES if name not in names]
    if missing:
        raise PolicyBundleError(f"policy bundle refused: it lacks {missing}")
    if SIGNATURE_FILE not in names:
        raise PolicySignatureError("policy bundle refused: it is unsigned")
    for info in infos:
        limit = LIMITS.get(info.filename, SIGNATURE_LIMIT)
        if info.compress_type != zipfile.ZIP_STORED or info.compress_size != info.file_size:
            raise PolicyBundleError(f"policy bundle refused: {info.filename} is compressed")
        if info.file_size > limit or info.compress_size > limit:
            raise PolicyBundleError(
                f"policy bundle refused: {info.filename} is {info.file_size} bytes "
                f"(at most {limit})"
            )
    return {i.filename: i for i in infos}


def _read(archive: zipfile.ZipFile, info: zipfile.ZipInfo) -> bytes:
    with archive.open(info) as handle:  # never more than the checked size
        data = handle.read(info.file_size + 1)
    if len(data) != info.file_size:
        raise PolicyBundleError(f"policy bundle refused: {info.filename} is not its stated size")
    return data


def _signature(raw: bytes) -> tuple[bytes, str]:
    try:
        record = json.loads(raw)
        value = base64.b64decode(str(record["signature"]), validate=True)
    except (ValueError, TypeError, KeyError, binascii.Error):
        raise PolicySignatureError("policy bundle refused: its signature is unreadable") from None
    if not isinstance(record, dict) or record.get("alg") != "ed25519":
        raise PolicySignatureError("policy bundle refused: not an Ed25519 signature")
    signer = re.sub(r"[^0-9a-f]", "", str(record.get("key_id", "")).lower())[:16]
    return value, signer or "?"  # only hex reaches a log line


def unpack(data: bytes, public_key: bytes) -> dict[str, bytes]:
    """The five files of a bundle whose signature verifies under `public_key` (raw Ed25519)."""
    if not isinstance(data, bytes | bytearray):
        raise PolicyBundleError("a policy bundle is bytes")
    if len(data) > MAX_BUNDLE_BYTES:
        raise PolicyBundleError(
            f"policy bundle refused: {len(data)} bytes (at most {MAX_BUNDLE_BYTES})"
        )
    _check_directory(data)
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            members = _members(archive)
            files = {name: _read(archive, members[name]) for name in FILES}
            signature, signer = _signature(_read(archive, members[SIGNATURE_FILE]))
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError) as exc:
        raise PolicyBundleError(f"not a policy bundle: {exc}") from None
    trusted = signing.key_id(public_key)
    try:
        signing.verify(manifest(files), signature, public_key)
    except signing.SigningError:
        why = (
            f"it is signed by key {signer}, not the trusted trainer key {trusted}"
            if signer != trusted
            else "its content changed after it was signed"
        )
        raise PolicySignatureError(f"policy bundle refused: {why}") from None
    return files


def read_version(data: bytes, public_key: bytes) -> dict[str, Any]:
    """A verified bundle as `PolicyRegistry.add_files` keyword arguments."""
    files = unpack(data, public_key)
    try:
        meta = json.loads(files["meta.json"])
        pieces = {
            "weights": files["policy.safetensors"],
            "spec": files["policy.json"].decode(),
            "config": files["config.yaml"].decode(),
            "metrics": json.loads(files["metrics.json"]),
        }
    except (ValueError, UnicodeDecodeError) as exc:
        raise PolicyBundleError(f"policy bundle: a file is unreadable: {exc}") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("version"), str):
        raise PolicyBundleError("policy bundle: meta.json names no version")
    if hashlib.sha256(pieces["weights"]).hexdigest() != meta.get("sha256"):
        raise PolicyBundleError("policy bundle: weights do not match their sha256")
    return {**pieces, "meta": meta, "version": check_version(meta["version"])}
