"""Where the Ray backend keeps what runs send back: a local folder or a pyarrow filesystem URI.

Nothing assumes a shared filesystem between Ray nodes: workers send their files to the driver
(task results and the `trainer.ray_backend` board actor), and only the driver writes here. A
plain path (the default: the experiment's `raw/runs`) is written with `pathlib`; a URI with a
scheme (`s3://bucket/prefix`, `gs://...`, `hdfs://...`, `file:///...`) goes through
`pyarrow.fs.FileSystem.from_uri` when pyarrow is installed (it is not a dependency of the
studio: install it on the driver to use such a URI).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from demos_store.atomic import SHARED, write_atomic

MANIFEST = "manifest.json"  # a file set's slot, names and SHA-256s, written after the files


class StorageError(ValueError):
    """A storage URI that cannot be used here."""


class RunStorage:
    """Files by relative path (`<folder>/seed-<k>/<name>`) under one root."""

    def __init__(self, root: str | Path) -> None:
        text = str(root)
        self.uri = text
        self._fs = None
        if "://" in text:
            try:
                from pyarrow import fs  # optional: only for remote storage URIs
            except ImportError:
                raise StorageError(
                    f"--storage {text}: a URI needs pyarrow (pip install pyarrow); "
                    "or give a directory"
                ) from None
            try:
                self._fs, self._root = fs.FileSystem.from_uri(text)
            except Exception as exc:  # pyarrow raises ArrowInvalid and friends
                raise StorageError(f"--storage {text}: {exc}") from None
        else:
            self._root = str(Path(text))

    def _path(self, rel: str) -> str:
        return f"{self._root.rstrip('/')}/{rel}"

    def write(self, rel: str, data: bytes) -> None:
        """Write one file atomically where the filesystem allows it (local: rename)."""
        if self._fs is None:
            path = Path(self._path(rel))
            path.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(path, data, mode=SHARED)
            return
        self._fs.create_dir(self._path(rel).rsplit("/", 1)[0], recursive=True)
        with self._fs.open_output_stream(self._path(rel)) as out:
            out.write(data)

    def read(self, rel: str) -> bytes | None:
        """A file's bytes, or None when it is not there."""
        if self._fs is None:
            path = Path(self._path(rel))
            return path.read_bytes() if path.is_file() else None
        from pyarrow import fs

        if self._fs.get_file_info(self._path(rel)).type != fs.FileType.File:
            return None
        with self._fs.open_input_stream(self._path(rel)) as src:
            return src.read()

    def delete(self, rel: str) -> None:
        """Remove a file if it is there."""
        if self._fs is None:
            Path(self._path(rel)).unlink(missing_ok=True)
        elif self.read(rel) is not None:
            self._fs.delete_file(self._path(rel))

    def write_set(self, folder: str, files: dict[str, bytes]) -> None:
        """Write files that only make sense together (a checkpoint's weights, state and
        metrics) so that a reader sees the previous set or this one, never a mix: the files
        go into the slot the manifest does not name (``a``/``b``), then ``MANIFEST`` (the
        slot and every file's SHA-256) is replaced. A writer killed before that leaves the
        previous set in force."""
        current = self._manifest(folder)
        slot = "b" if current is not None and current["slot"] == "a" else "a"
        for name, data in files.items():
            self.write(f"{folder}/{slot}/{name}", data)
        digests = {name: hashlib.sha256(data).hexdigest() for name, data in files.items()}
        manifest = {"slot": slot, "files": digests}
        self.write(f"{folder}/{MANIFEST}", json.dumps(manifest, sort_keys=True).encode())

    def read_set(self, folder: str) -> dict[str, bytes] | None:
        """The set :meth:`write_set` last completed in ``folder``; None when there is none or
        a file no longer matches its hash (something else wrote there)."""
        manifest = self._manifest(folder)
        if manifest is None:
            return None
        files: dict[str, bytes] = {}
        for name, digest in manifest["files"].items():
            data = self.read(f"{folder}/{manifest['slot']}/{name}")
            if data is None or hashlib.sha256(data).hexdigest() != digest:
                return None
            files[name] = data
        return files

    def _manifest(self, folder: str) -> dict | None:
        raw = self.read(f"{folder}/{MANIFEST}")
        try:
            manifest = json.loads(raw) if raw is not None else None
        except ValueError:
            return None
        ok = (
            isinstance(manifest, dict)
            and manifest.get("slot") in ("a", "b")
            and isinstance(manifest.get("files"), dict)
        )
        return manifest if ok else None
