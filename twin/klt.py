"""The small load carrier (SLC): a VDA KLT 4147 box, as collision boxes in the bin frame.

Dimensions of the VDA 4147 (R-KLT 4147, nominal 400 × 300 mm): outer 396 × 297 mm,
147.5 mm tall with feet; inner 346 × 265 mm. The real wall is a ribbed 2-3 mm shell whose
outer rim makes it 25 mm thick at the top (outer minus inner, halved, along the long side);
we model each wall as a solid slab of that rim thickness, which also keeps a gripper from
tunnelling through a wall within one control step. Floor: 17.5 mm (147.5 - 130 inner depth).

The bin frame has its origin at the centre of the inner floor surface, z up.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Klt:
    """A box-shaped small load carrier."""

    name: str = "VDA KLT 4147"
    inner_length: float = 0.346  # x, m
    inner_width: float = 0.265  # y, m
    inner_height: float = 0.130  # z, m
    outer_length: float = 0.396
    outer_width: float = 0.297
    floor_thickness: float = 0.0175

    @property
    def half_inner(self) -> tuple[float, float]:
        return self.inner_length / 2, self.inner_width / 2

    def boxes(self) -> list[tuple[str, tuple[float, float, float], tuple[float, float, float]]]:
        """(name, half-size, centre) of the floor slab and the four wall slabs."""
        hx, hy = self.half_inner
        ox, oy = self.outer_length / 2, self.outer_width / 2
        h = self.inner_height
        tx, ty = ox - hx, oy - hy
        floor = ("floor", (ox, oy, self.floor_thickness / 2), (0.0, 0.0, -self.floor_thickness / 2))
        return [
            floor,
            ("wall_-x", (tx / 2, oy, h / 2), (-hx - tx / 2, 0.0, h / 2)),
            ("wall_+x", (tx / 2, oy, h / 2), (hx + tx / 2, 0.0, h / 2)),
            ("wall_-y", (hx, ty / 2, h / 2), (0.0, -hy - ty / 2, h / 2)),
            ("wall_+y", (hx, ty / 2, h / 2), (0.0, hy + ty / 2, h / 2)),
        ]


KLT_4147 = Klt()
KLT_6429 = Klt(
    name="VDA KLT 6429",
    inner_length=0.544,
    inner_width=0.364,
    inner_height=0.260,
    outer_length=0.594,
    outer_width=0.396,
    floor_thickness=0.020,
)
