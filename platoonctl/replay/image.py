"""Post-process a sumo-gui screenshot (Pillow, a matplotlib dependency): crop the requested
boundary out of the captured canvas at the requested size, and draw the colour legend."""

from __future__ import annotations

from pathlib import Path

from platoonctl.replay.colours import PALETTE, ROLES

FAMILY_LABELS = {"cav": "CAV", "chv": "CHV", "av": "AV", "hv": "HV"}
ROLE_LABELS = {"lead": "platoon leader", "member": "platoon member", "free": "no platoon"}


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


def finish_screenshot(
    png: Path, out: Path, visible: Box, wanted: Box, size: tuple[int, int], title: str
) -> None:
    """Crop ``wanted`` out of the canvas capture ``png``, scale it to ``size`` (nearest
    neighbour: the class colours stay exact), draw the legend, write ``out`` atomically."""
    from PIL import Image

    with Image.open(png) as im:
        img = im.convert("RGB")
    box = crop_box(visible, wanted, img.width, img.height)
    img = img.crop(box)
    if img.size != size:
        img = img.resize(size, Image.Resampling.NEAREST)
    draw_legend(img, title)
    tmp = out.with_name(out.name + ".tmp.png")
    img.save(tmp, format="PNG")
    tmp.replace(out)


def draw_legend(img, title: str) -> None:
    """Overlay a legend box (top-left) on the Pillow image ``img`` in place."""
    from PIL import ImageDraw, ImageFont

    draw = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    sw, row_h, pad = 12, 15, 6
    col_w = 34
    label_w = max(int(draw.textlength(ROLE_LABELS[r], font=font)) for r in ROLES) + 8
    fams = list(FAMILY_LABELS)
    box_w = pad * 2 + label_w + col_w * len(fams) + 70
    box_h = pad * 2 + row_h * (len(ROLES) + 2)
    box_w = min(box_w, img.width)
    box_h = min(box_h, img.height)
    draw.rectangle([0, 0, box_w, box_h], fill=(255, 255, 255), outline=(90, 90, 90))
    y = pad
    draw.text((pad, y), title, fill=(0, 0, 0), font=font)
    y += row_h
    for j, fam in enumerate(fams):
        draw.text((pad + label_w + j * col_w, y), FAMILY_LABELS[fam], fill=(0, 0, 0), font=font)
    draw.text((pad + label_w + len(fams) * col_w, y), "leader", fill=(0, 0, 0), font=font)
    for i, role in enumerate(ROLES):
        yy = y + row_h * (i + 1)
        draw.text((pad, yy), ROLE_LABELS[role], fill=(0, 0, 0), font=font)
        for j, fam in enumerate(fams):
            x0 = pad + label_w + j * col_w
            draw.rectangle([x0, yy + 1, x0 + sw * 2, yy + sw - 1], fill=PALETTE[fam][role])
        if i == 0:
            x0 = pad + label_w + len(fams) * col_w
            draw.rectangle([x0, yy + 1, x0 + sw * 2, yy + sw - 1], fill=PALETTE["leader"]["lead"])
