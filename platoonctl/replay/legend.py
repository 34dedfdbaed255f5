"""Draw the colour legend and the replay time onto a screenshot (Pillow, a matplotlib dependency)."""

from __future__ import annotations

from pathlib import Path

from platoonctl.replay.colours import PALETTE, ROLES

FAMILY_LABELS = {"cav": "CAV", "chv": "CHV", "av": "AV", "hv": "HV"}
ROLE_LABELS = {"lead": "platoon leader", "member": "platoon member", "free": "no platoon"}


def draw_legend(png: Path, title: str) -> None:
    """Overlay a legend box (top-left) on ``png`` in place; the image size is unchanged."""
    from PIL import Image, ImageDraw, ImageFont

    with Image.open(png) as im:
        img = im.convert("RGB")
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
    tmp = png.with_name(png.name + ".tmp.png")
    img.save(tmp, format="PNG")
    tmp.replace(png)
