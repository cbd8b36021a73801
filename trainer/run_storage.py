"""Where the Ray backend keeps what runs send back: a local folder or a pyarrow filesystem URI.

Nothing assumes a shared filesystem between Ray nodes: workers send their files to the driver
(task results and the `trainer.ray_backend` board actor), and only the driver writes here. A
plain path (the default: the experiment's `raw/runs`) is written with `pathlib`; a URI with a
scheme (`s3://bucket/prefix`, `gs://...`, `hdfs://...`, `file:///...`) goes through
`pyarrow.fs.FileSystem.from_uri` when pyarrow is installed (it is not a dependency of the
studio: install it on the driver to use such a URI).
"""

from __future__ import annotations

from pathlib import Path

from demos_store.atomic import SHARED, write_atomic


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
