"""ITF tennis court geometry in the world (odom) frame used by every stage.

World frame: origin on the ground at the centre of the robot's baseline, +x along the
court towards the net and the opponent, +y to the robot's left, +z up. The robot starts
near the origin facing +x; the opponent's baseline is at x = COURT_LENGTH_M.
"""
from __future__ import annotations

from dataclasses import dataclass

COURT_LENGTH_M = 23.77
SINGLES_WIDTH_M = 8.23
DOUBLES_WIDTH_M = 10.97
SERVICE_LINE_FROM_NET_M = 6.40
NET_HEIGHT_CENTRE_M = 0.914
NET_HEIGHT_POST_M = 1.07
NET_POST_OUTSIDE_DOUBLES_M = 0.914
LINE_WIDTH_M = 0.05


@dataclass(frozen=True, kw_only=True)
class Court:
    """Court layout; all lengths in metres in the world frame."""

    length_m: float = COURT_LENGTH_M
    singles_width_m: float = SINGLES_WIDTH_M
    doubles_width_m: float = DOUBLES_WIDTH_M
    service_line_from_net_m: float = SERVICE_LINE_FROM_NET_M
    net_height_centre_m: float = NET_HEIGHT_CENTRE_M
    net_height_post_m: float = NET_HEIGHT_POST_M

    @property
    def net_x_m(self) -> float:
        """x of the net plane [m]."""
        return self.length_m / 2.0

    def net_height_at(self, y_m: float) -> float:
        """Net height [m] at lateral position y: it sags linearly from the posts to the centre strap."""
        half_span = self.doubles_width_m / 2.0 + NET_POST_OUTSIDE_DOUBLES_M
        frac = min(abs(y_m) / half_span, 1.0)
        return self.net_height_centre_m + (self.net_height_post_m - self.net_height_centre_m) * frac

    def in_opponent_singles(self, x_m: float, y_m: float) -> bool:
        """True when a ground point lies inside the opponent's singles court (lines count as in)."""
        half = self.singles_width_m / 2.0 + LINE_WIDTH_M / 2.0
        return self.net_x_m < x_m <= self.length_m + LINE_WIDTH_M / 2.0 and abs(y_m) <= half

    def in_robot_half(self, x_m: float, y_m: float, margin_m: float = 0.0) -> bool:
        """True when a ground point lies in the robot's singles half (optionally widened by a margin)."""
        half = self.singles_width_m / 2.0 + margin_m
        return -margin_m <= x_m < self.net_x_m and abs(y_m) <= half
