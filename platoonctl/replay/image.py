"""Compose the screenshot (Pillow, a matplotlib dependency): crop the captured strip out of the
sumo-gui canvas, fold it into rows (front first, see layout.py) and draw the legend band."""

from __future__ import annotations

from pathlib import Path

from platoonctl import atomic
from platoonctl.replay.colours import PALETTE, ROLES
from platoonctl.replay.layout import LEGEND_H, Layout

FAMILY_LABELS = {"cav": "CAV", "chv": "CHV", "av": "AV", "hv": "HV"}
SHADES_TEXT = "shade: dark = platoon leader, full = platoon member, light = no platoon"

Box = tuple[float, float, float, float]  # xmin, ymin, xmax, ymax [m]


def crop_box(visible: Box, wanted: Box, img_w: int, img_h: int) -> tuple[int, int, int, int]:
    """Pixel box (left, top, right, bottom) of ``wanted`` in a canvas image showing ``visible``
    (image y grows downwards, world y upwards); clipped to the image."""
    vx0, vy0, vx1, vy1 = visible
    wx0, wy0, wx1, wy1 = wanted
    sx, sy = img_w / (vx1 - vx0), img_h / (vy1 - vy0)
    left = round((wx0 - vx0) * sx)
    right = round((wx1 - vx0) * sx)
    top = round((vy1 - wy1) * sy)
    bottom = round((vy1 - wy0) * sy)
    left, top = max(0, left), max(0, top)
    right, bottom = min(img_w, max(right, left + 1)), min(img_h, max(bottom, top + 1))
    return left, top, right, bottom


def finish_screenshot(raw: Path, out: Path, visible: Box, layout: Layout, title: str) -> None:
    """``raw``: the sumo-gui canvas capture showing ``visible``.  Writes ``out`` atomically,
    exactly ``layout.size`` px.  Scaling is nearest-neighbour so the class colours stay exact."""
    from PIL import Image, ImageDraw, ImageFont

    with Image.open(raw) as im:
        canvas = im.convert("RGB")
    s = layout.strip
    strip = canvas.crop(crop_box(visible, (s.xmin, s.ymin, s.xmax, s.ymax), *canvas.size))
    if strip.size != layout.canvas:
        strip = strip.resize(layout.canvas, Image.Resampling.NEAREST)
    w, h = layout.size
    img = Image.new("RGB", (w, h), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    for row in range(layout.rows):
        k = layout.rows - 1 - row if layout.front_at_max_x else row
        seg = strip.crop((k * w, 0, (k + 1) * w, layout.row_h))
        y = LEGEND_H + row * layout.row_h
        img.paste(seg, (0, y))
        if layout.rows > 1:
            a, b = layout.segment_x(row)
            draw.line([(0, y), (w, y)], fill=(200, 200, 200))
            draw.text(
                (4, y + 2), f"row {row + 1}: x = {a:.0f}..{b:.0f} m", fill=(90, 90, 90), font=font
            )
    draw_legend(draw, font, title, w)
    with atomic.replacing(out) as tmp:
        img.save(tmp, format="PNG")


def screenshot_title(what: str, t: float, layout: Layout, exaggeration: float) -> str:
    """The legend band's first line (replay and ``run --gui-screenshot``)."""
    return (f"{what}   t = {t:.1f} s   front of the traffic in row 1, driving "
            f"{'right' if layout.front_at_max_x else 'left'}   (vehicles drawn "
            f"x{exaggeration:.0f} size)")


def draw_legend(draw, font, title: str, width: int) -> None:
    """The legend band (LEGEND_H px) at the top: title, then the swatches per type and role."""
    draw.rectangle([0, 0, width - 1, LEGEND_H - 1], fill=(255, 255, 255))
    draw.line([(0, LEGEND_H - 1), (width, LEGEND_H - 1)], fill=(90, 90, 90))
    draw.text((6, 4), title, fill=(0, 0, 0), font=font)
    x, y = 6, 24
    sw, gap = 18, 3
    for fam, label in FAMILY_LABELS.items():
        draw.text((x, y), label, fill=(0, 0, 0), font=font)
        x += int(draw.textlength(label, font=font)) + 5
        for role in ROLES:
            draw.rectangle([x, y + 1, x + sw, y + 11], fill=PALETTE[fam][role])
            x += sw + gap
        x += 12
    draw.text((x, y), "leader", fill=(0, 0, 0), font=font)
    x += int(draw.textlength("leader", font=font)) + 5
    draw.rectangle([x, y + 1, x + sw, y + 11], fill=PALETTE["leader"]["lead"])
    x += sw + 16
    draw.text((x, y), SHADES_TEXT, fill=(60, 60, 60), font=font)
