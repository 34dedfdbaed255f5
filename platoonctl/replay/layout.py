"""Framing of the screenshot (pure).

The platoonctl road is one straight edge along x, and 100 vehicles at 20 m/s fill about 4 km of
it: drawn in one 1600 px row a car would be 2 px long.  The screenshot therefore captures one
long strip of road (a canvas up to MAX_CANVAS_PX wide) and folds it into ``rows`` rows of the
output image, front of the traffic first (row 1 = the segment with the lead vehicle, row 2 = the
segment behind it, ...), each row read in the direction of travel.  Rows are chosen so that a
pixel covers at most TARGET_M_PER_PX metres.  A legend band of LEGEND_H px sits on top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from platoonctl.errors import PlatoonctlError
from platoonctl.replay.colours import road_order
from platoonctl.replay.fcd import Fcd
from platoonctl.replay.files import View

LEGEND_H = 44  # px
MIN_ROW_H = 36  # px
MAX_ROWS = 8
MAX_CANVAS_PX = 8192  # widest canvas sumo-gui is asked to render (OpenGL viewport limits)
TARGET_M_PER_PX = 0.6
#: the screenshot's size (replay --size default, run --gui-screenshot) [px]
SCREENSHOT_SIZE = (1600, 400)
#: sumo-gui's window around its canvas: frame, menus and tool bars (measured) [px]
GUI_CHROME_PX = (10, 186)
#: vehicle exaggeration grows with metres per pixel so cars stay visible, capped so that
#: exaggerated cars at the tightest spacing (CACC 0.6 s at 20 m/s: 19 m front to front) do not
#: overlap (3 x 5 m = 15 m)
EXAGGERATION_PER_M_PX = 2.0
EXAGGERATION_MIN = 2.0
EXAGGERATION_MAX = 3.0
#: vehicle exaggeration of the live view (``run --gui``; fixed at sumo-gui's start): the cap,
#: which the tightest spacing still allows
LIVE_EXAGGERATION = EXAGGERATION_MAX
Y_MARGIN_M = 10.0  # across the road: the lane plus exaggerated vehicle widths


@dataclass(frozen=True)
class Layout:
    strip: View  # world boundary of the captured strip [m]
    rows: int
    size: tuple[int, int]  # output image (W, H) [px]
    row_h: int  # px
    front_at_max_x: bool  # traffic drives towards +x: row 1 is the strip's right end

    @property
    def canvas(self) -> tuple[int, int]:
        """Pixel size the strip is rendered at before folding."""
        return self.rows * self.size[0], self.row_h

    def segment_x(self, row: int) -> tuple[float, float]:
        """World x range [m] shown in ``row`` (0 = first row)."""
        width = (self.strip.xmax - self.strip.xmin) / self.rows
        k = self.rows - 1 - row if self.front_at_max_x else row
        return self.strip.xmin + k * width, self.strip.xmin + (k + 1) * width


def live_window(size: tuple[int, int] = SCREENSHOT_SIZE) -> tuple[int, int]:
    """sumo-gui window [px] of ``run --gui`` whose canvas holds the widest strip of a
    screenshot of ``size`` (max_rows rows side by side) at 1:1 scale."""
    w, h = size
    return (max_rows(size) * w + GUI_CHROME_PX[0], h - LEGEND_H + GUI_CHROME_PX[1])


def max_rows(size: tuple[int, int]) -> int:
    w, h = size
    return max(1, min(MAX_ROWS, MAX_CANVAS_PX // w, (h - LEGEND_H) // MIN_ROW_H))


def screenshot_layout(
    fcd: Fcd,
    t_index: int,
    size: tuple[int, int],
    view_width_m: float | None = None,
    rows: int | None = None,
) -> Layout:
    """Frame the vehicles of timestep ``t_index`` (all, or ``view_width_m`` of road from the
    front vehicle backwards) in ``rows`` rows (default: as few as keep <= TARGET_M_PER_PX)."""
    order = road_order(fcd, np.flatnonzero(fcd.t_idx == t_index))
    if order.size == 0:
        raise PlatoonctlError(f"no vehicles at t = {fcd.times[t_index]:g} s to frame")
    return points_layout(fcd.x[order], fcd.y[order], size, view_width_m, rows)


def points_layout(
    x: np.ndarray,
    y: np.ndarray,
    size: tuple[int, int],
    view_width_m: float | None = None,
    rows: int | None = None,
    max_rows_: int | None = None,
) -> Layout:
    """Frame vehicles at (x, y) [m], in road order (front first): see screenshot_layout.
    ``max_rows_``: at most that many rows (a canvas narrower than MAX_CANVAS_PX)."""
    w, h = size
    if h - LEGEND_H < MIN_ROW_H:
        raise PlatoonctlError(f"--size: height must be >= {LEGEND_H + MIN_ROW_H} px, got {h}")
    limit = max_rows(size) if max_rows_ is None else max(1, min(max_rows(size), max_rows_))
    if rows is not None and not 1 <= rows <= limit:
        raise PlatoonctlError(f"--rows: must be 1..{limit} for --size {w}x{h}, got {rows}")
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.size == 0:
        raise PlatoonctlError("no vehicles to frame")
    if view_width_m is not None:
        keep = np.hypot(x - x[0], y - y[0]) <= view_width_m
        x, y = x[keep], y[keep]
    x0, x1, y0, y1 = float(x.min()), float(x.max()), float(y.min()), float(y.max())
    forward = bool(x[0] >= x[-1])
    along_x = (x1 - x0) >= (y1 - y0)
    # positions are front bumpers: the rear margin also covers an exaggerated car (15 m)
    span = max(x1 - x0, view_width_m or 0.0, 30.0)
    margin = 20.0 + 0.01 * span
    if view_width_m is not None and x1 - x0 < view_width_m:
        if forward:
            x0 = x1 - view_width_m
        else:
            x1 = x0 + view_width_m
    xa, xb = x0 - margin, x1 + margin
    if not along_x:  # not the platoonctl straight road: fit the bounding box, one row
        rows = 1
    elif rows is None:
        rows = int(np.clip(math.ceil((xb - xa) / (w * TARGET_M_PER_PX)), 1, limit))
    row_h = (h - LEGEND_H) // rows
    cw = rows * w
    height_m = (y1 - y0) + 2 * Y_MARGIN_M
    width_m = xb - xa
    if width_m / height_m > cw / row_h:
        height_m = width_m * row_h / cw
    else:
        grow = height_m * cw / row_h - width_m
        xa, xb = xa - grow / 2, xb + grow / 2
        width_m = xb - xa
    m_per_px = width_m / cw
    ex = float(np.clip(EXAGGERATION_PER_M_PX * m_per_px, EXAGGERATION_MIN, EXAGGERATION_MAX))
    cy = (y0 + y1) / 2
    strip = View(xa, cy - height_m / 2, xb, cy + height_m / 2, ex)
    return Layout(strip=strip, rows=rows, size=size, row_h=row_h, front_at_max_x=forward)
