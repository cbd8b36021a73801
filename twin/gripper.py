"""Collision model of the two-finger parallel gripper, in the TCP frame.

TCP frame: origin between the fingertips; z is the approach direction (palm to fingertips),
x the direction in which the fingers close, y along the fingers' width. The fingers stand
open (the grasp is judged at the open pose: the episode ends before the fingers would close).
A wrist cylinder above the palm stands for the robot flange, so deep approaches between
neighbouring parts collide as they would on a real cell.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Gripper:
    opening: float = 0.050  # inner gap between the open fingers, m
    finger_length: float = 0.060
    finger_thickness: float = 0.010  # along x
    finger_width: float = 0.020  # along y
    palm_height: float = 0.030
    palm_width: float = 0.040  # along y
    wrist_radius: float = 0.035
    wrist_length: float = 0.080

    def boxes(self) -> list[tuple[str, tuple[float, float, float], tuple[float, float, float]]]:
        """(name, half-size, centre) of fingers and palm in the TCP frame."""
        fx = self.opening / 2 + self.finger_thickness / 2
        fz = -self.finger_length / 2
        finger = (self.finger_thickness / 2, self.finger_width / 2, self.finger_length / 2)
        palm_half_x = self.opening / 2 + self.finger_thickness + 0.005
        palm = (palm_half_x, self.palm_width / 2, self.palm_height / 2)
        palm_z = -self.finger_length - self.palm_height / 2
        return [
            ("finger_left", finger, (-fx, 0.0, fz)),
            ("finger_right", finger, (fx, 0.0, fz)),
            ("palm", palm, (0.0, 0.0, palm_z)),
        ]

    def wrist(self) -> tuple[float, float, float]:
        """(radius, half-length, centre z) of the wrist cylinder along the TCP z axis."""
        z = -self.finger_length - self.palm_height - self.wrist_length / 2
        return self.wrist_radius, self.wrist_length / 2, z
