"""Keep a screenshot PNG under `MAX_BYTES`: fewer colour levels until it fits.

The PNGs are committed, so each must stay small. Chromium decodes and re-encodes them (the
venv has no image library): the picture is drawn on a canvas, each channel rounded to fewer
levels (flat UI colours do not change; the 3D view's gradients get coarser steps), and
`canvas.toDataURL("image/png")` writes it again, which deflate then packs far better.
"""

from __future__ import annotations

import base64
from pathlib import Path

from playwright.sync_api import Page

MAX_BYTES = 300 * 1024

POSTERIZE = """async ([png, bits]) => {
  const img = new Image();
  img.src = "data:image/png;base64," + png;
  await img.decode();
  const canvas = document.createElement("canvas");
  canvas.width = img.naturalWidth;
  canvas.height = img.naturalHeight;
  const ctx = canvas.getContext("2d");
  ctx.drawImage(img, 0, 0);
  const data = ctx.getImageData(0, 0, canvas.width, canvas.height);
  const px = data.data, step = 1 << (8 - bits), half = step >> 1;
  for (let i = 0; i < px.length; i++) {
    if ((i & 3) === 3) { px[i] = 255; continue; }
    px[i] = Math.min(255, ((px[i] + half) & ~(step - 1)));
  }
  ctx.putImageData(data, 0, 0);
  return canvas.toDataURL("image/png").split(",", 2)[1];
}"""


def shrink(path: Path, page: Page, max_bytes: int = MAX_BYTES) -> int:
    """Re-encode ``path`` with 6, then 5, then 4 bits a channel until it fits; its new size."""
    size = path.stat().st_size
    if size <= max_bytes:
        return size
    original = base64.b64encode(path.read_bytes()).decode()
    for bits in (6, 5, 4, 3):
        smaller = base64.b64decode(page.evaluate(POSTERIZE, [original, bits]))
        if len(smaller) <= max_bytes or bits == 3:
            path.write_bytes(smaller)
            return len(smaller)
    return path.stat().st_size  # not reached
