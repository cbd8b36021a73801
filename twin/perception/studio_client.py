"""`avstudio perceive --studio URL`: send the scan to a running studio's ``POST /api/perceive``.

The studio keeps its part models built (`server.core.perception_cache`), so this path pays
neither the models nor the imports of the estimator (open3d, scipy, trimesh, MuJoCo): only the
standard library, and a multipart body written here. Nothing of the reply is executed; it is
JSON, read with ``json.loads``.
"""

from __future__ import annotations

import json
import os
import secrets
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

from twin.perception.errors import PerceptionError


class StudioUnreachable(RuntimeError):
    """No studio answered at the URL (a runtime failure: exit 1, not a usage error)."""


def studio_token(given: str | None, data_dir: Path) -> str:
    """--token, else AVSTUDIO_TOKEN, else ``<data-dir>/token`` (what ``avstudio serve`` made)."""
    token = given or os.environ.get("AVSTUDIO_TOKEN")
    if token and token.strip():
        return token.strip()
    path = Path(data_dir) / "token"
    try:
        text = path.read_text().strip()
    except OSError:
        text = ""
    if not text:
        raise PerceptionError(
            f"--studio needs the studio's token: give --token, set AVSTUDIO_TOKEN, or point "
            f"--data-dir at the studio's data folder (no token in {path})"
        )
    return text


def model_fields(models: list[str] | None) -> list[str]:
    """CLI ``--model`` values as the endpoint's ``model`` fields: a bare NAME is a built-in
    part (``NAME=builtin``); ``NAME=FILE[:unit]`` names a file in the studio's models folder."""
    out = []
    for item in models or []:
        name, sep, rest = (p.strip() for p in item.partition("="))
        if not name:
            raise PerceptionError(f"--model takes NAME or NAME=FILE[:unit], got {item!r}")
        out.append(f"{name}={rest}" if sep and rest else f"{name}=builtin")
    return out


def _multipart(fields: list[tuple[str, str]], files: list[tuple[str, str, bytes]]):
    boundary = "avstudio-" + secrets.token_hex(12)
    parts: list[bytes] = []
    for name, value in fields:
        parts.append(
            f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"\r\n\r\n'
            f"{value}\r\n".encode()
        )
    for name, filename, data in files:
        safe = filename.replace('"', "_").replace("\r", "_").replace("\n", "_")
        parts.append(
            f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"; '
            f'filename="{safe}"\r\nContent-Type: application/octet-stream\r\n\r\n'.encode()
            + data
            + b"\r\n"
        )
    parts.append(f"--{boundary}--\r\n".encode())
    return b"".join(parts), f"multipart/form-data; boundary={boundary}"


def _read(path: str | None, what: str) -> tuple[str, bytes] | None:
    if path is None:
        return None
    try:
        return Path(path).name, Path(path).read_bytes()
    except OSError as exc:
        raise PerceptionError(f"cannot read {what} {path}: {exc.strerror or exc}") from None


def perceive_remote(
    url: str,
    token: str,
    *,
    cloud: str | None,
    depth: str | None,
    color: str | None,
    form: dict[str, Any],
    timeout_s: float = 600.0,
) -> dict[str, Any]:
    """The studio's JSON answer for one scan; PerceptionError for a refused input (its 4xx
    message), StudioUnreachable when nothing (or no studio) answers."""
    if (cloud is None) == (depth is None):
        raise PerceptionError(
            "give exactly one input: a point cloud (--cloud FILE) or a depth image "
            "(--depth PNG --depth-scale S --intrinsics fx,fy,cx,cy)"
        )
    name, data = _read(cloud, "--cloud") or _read(depth, "--depth")  # type: ignore[misc]
    files = [("file", name, data)]
    if (colour := _read(color, "--color")) is not None:
        files.append(("color", *colour))
    fields: list[tuple[str, str]] = []
    for key, value in form.items():
        for v in value if isinstance(value, list) else [value]:
            if v is not None:
                fields.append((key, str(v).lower() if isinstance(v, bool) else str(v)))
    body, content_type = _multipart(fields, files)
    endpoint = url.rstrip("/") + "/api/perceive"
    if not endpoint.startswith(("http://", "https://")):
        raise PerceptionError(f"--studio takes the studio's URL (http://host:port), got {url!r}")
    request = urllib.request.Request(
        endpoint,
        data=body,
        method="POST",
        headers={"Authorization": f"Bearer {token}", "Content-Type": content_type},
    )
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as reply:
            return json.loads(reply.read())
    except urllib.error.HTTPError as exc:
        detail = _detail(exc)
        if 400 <= exc.code < 500:
            raise PerceptionError(f"the studio refused the scan ({exc.code}): {detail}") from None
        raise StudioUnreachable(f"the studio at {url} failed ({exc.code}): {detail}") from None
    except (urllib.error.URLError, OSError, ValueError) as exc:
        why = getattr(exc, "reason", exc)
        raise StudioUnreachable(f"no studio answered at {url}: {why}") from None


def _detail(exc: urllib.error.HTTPError) -> str:
    try:
        detail = json.loads(exc.read()).get("detail")
    except (ValueError, AttributeError, OSError):
        detail = None
    return str(detail) if detail else exc.reason or "no detail"
