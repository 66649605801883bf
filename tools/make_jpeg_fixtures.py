#!/usr/bin/env python3
"""Writes the JPEG decoding fixtures under tests/fixtures/jpeg/ (tests/integration/jpeg_decode.rs reads them):

    pip install pillow numpy imageio simplejpeg
    python tools/make_jpeg_fixtures.py

Each case is a small synthetic JPEG (37x29 or 64x48: sizes that are not whole MCUs) of one kind:
baseline 4:4:4 / 4:2:2 / 4:2:0 / 4:4:0, progressive, restart markers, RGB colour space, greyscale,
an EXIF orientation tag, CMYK and YCCK. Pillow writes them, except 4:4:0 and YCCK, which Pillow
cannot write: those come from simplejpeg (libjpeg-turbo's TurboJPEG). Next to each JPEG goes
NAME.png, the pixels Pillow decodes it to (`Image.open`, no EXIF transpose: what imageio hands
the reference pipeline, checked here), or, for CMYK and YCCK, none: vidm refuses those.
manifest.txt records the versions that made them.
"""

import io
import pathlib

import imageio.v3 as iio
import numpy as np
import PIL
import simplejpeg
from PIL import Image, features

OUT = pathlib.Path(__file__).resolve().parent.parent / "tests" / "fixtures" / "jpeg"


def synthetic(width, height, channels=3, seed=0):
    """Gradients, hard edges and noise: chroma edges make upsampling differences show."""
    rng = np.random.RandomState(seed)
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    planes = [
        255 * x / (width - 1),
        255 * (0.5 + 0.5 * np.sin(x / 3.0 + y / 5.0)),
        np.where((x // 7 + y // 5) % 2 == 0, 230.0, 25.0),
        255 * y / (height - 1),
    ][:channels]
    img = np.stack(planes, axis=-1) + rng.normal(0, 12, (height, width, channels))
    return np.clip(img, 0, 255).astype(np.uint8)


def pillow(array, **save):
    """Pillow's JPEG of an (H, W) grey, (H, W, 3) RGB or (H, W, 4) CMYK array."""
    buf = io.BytesIO()
    if array.ndim == 3 and array.shape[2] == 4:
        img = Image.frombytes("CMYK", (array.shape[1], array.shape[0]), array.tobytes())
    else:
        img = Image.fromarray(array)
    img.save(buf, "JPEG", quality=90, **save)
    return buf.getvalue()


def exif_rotated():
    exif = Image.Exif()
    exif[0x0112] = 6  # Orientation: rotate 90 CW to display.
    return {"exif": exif.tobytes()}


CASES = {
    "baseline-444-37x29": lambda: pillow(synthetic(37, 29), subsampling=0),
    "baseline-422-37x29": lambda: pillow(synthetic(37, 29), subsampling=1),
    "baseline-420-37x29": lambda: pillow(synthetic(37, 29), subsampling=2),
    "baseline-420-64x48": lambda: pillow(synthetic(64, 48, seed=1), subsampling=2),
    "baseline-440-37x29": lambda: simplejpeg.encode_jpeg(synthetic(37, 29), quality=90, colorsubsampling="440"),
    "progressive-420-37x29": lambda: pillow(synthetic(37, 29, seed=2), subsampling=2, progressive=True),
    "progressive-444-64x48": lambda: pillow(synthetic(64, 48, seed=3), subsampling=0, progressive=True),
    "restart-420-64x48": lambda: pillow(synthetic(64, 48, seed=4), subsampling=2, restart_marker_blocks=3),
    "rgb-colourspace-37x29": lambda: pillow(synthetic(37, 29, seed=5), subsampling=0, keep_rgb=True),
    "grey-37x29": lambda: pillow(synthetic(37, 29, seed=6)[..., 1]),
    "grey-progressive-64x48": lambda: pillow(synthetic(64, 48, seed=7)[..., 2], progressive=True),
    "exif-orientation-6-37x29": lambda: pillow(synthetic(37, 29, seed=8), subsampling=2, **exif_rotated()),
    "cmyk-37x29": lambda: pillow(synthetic(37, 29, 4, seed=9)),
    "ycck-37x29": lambda: simplejpeg.encode_jpeg(synthetic(37, 29, 4, seed=10), quality=90, colorspace="CMYK", colorsubsampling="420"),
}


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    for old in OUT.glob("*"):
        old.unlink()
    lines = [f"Pillow {PIL.__version__} (libjpeg-turbo {features.version('libjpeg_turbo')}), simplejpeg {simplejpeg.__version__}"]
    for name, make in CASES.items():
        jpeg = make()
        (OUT / f"{name}.jpg").write_bytes(jpeg)
        img = Image.open(io.BytesIO(jpeg))
        decoded = np.asarray(img)
        assert np.array_equal(decoded, iio.imread(jpeg, extension=".jpg")), f"{name}: imageio and Pillow differ"
        if img.mode in ("RGB", "L"):
            Image.fromarray(decoded).save(OUT / f"{name}.png")
            what = f"{img.mode} -> {name}.png"
        else:
            what = f"{img.mode}, Adobe transform {img.info.get('adobe_transform')} (vidm refuses it; no .png)"
        lines.append(f"{name}.jpg: {img.size[0]}x{img.size[1]}, sampling {[(h, v) for _, h, v, _ in img.layer]}, {what}")
    (OUT / "manifest.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
