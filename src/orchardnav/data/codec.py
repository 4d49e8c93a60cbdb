"""Frame codecs: camera frames as bytes and back (JPEG, PNG, raw uint8)."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from orchardnav.errors import OrchardNavError

JPEG_QUALITY = 95
"""JPEG quality the recorder writes at (Pillow's scale, 1–95)."""


def check_frame(image: np.ndarray) -> np.ndarray:
    """Check a camera frame: uint8 (H, W, 3) RGB; returns it C-contiguous."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise OrchardNavError(
            f"image must be a uint8 numpy array, got {getattr(image, 'dtype', type(image))}"
        )
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] < 1 or image.shape[1] < 1:
        raise OrchardNavError(f"image must be (H, W, 3) RGB, got shape {image.shape}")
    if image.shape[0] > 65535 or image.shape[1] > 65535:
        raise OrchardNavError(f"image too large: {image.shape}")
    return np.ascontiguousarray(image)


def encode(image: np.ndarray, codec: str, quality: int = JPEG_QUALITY) -> bytes:
    """Encode a uint8 (H, W, 3) RGB frame with ``codec`` (``jpeg``, ``png``, ``raw``)."""
    if codec == "raw":
        return image.tobytes()
    buf = io.BytesIO()
    if codec == "jpeg":
        Image.fromarray(image).save(buf, format="JPEG", quality=quality)
    elif codec == "png":
        Image.fromarray(image).save(buf, format="PNG", compress_level=1)
    else:
        raise OrchardNavError(f"unknown frame codec {codec!r}; expected jpeg, png or raw")
    return buf.getvalue()


def decode(data: bytes | memoryview, codec: str, height: int, width: int) -> np.ndarray:
    """Decode one frame to uint8 (height, width, 3) RGB."""
    if codec == "raw":
        arr = np.frombuffer(data, dtype=np.uint8)
        if arr.size != height * width * 3:
            raise OrchardNavError(
                f"raw frame has {arr.size} bytes, expected {height}×{width}×3"
            )
        return arr.reshape(height, width, 3)
    img = Image.open(io.BytesIO(data))
    img.load()
    if img.mode != "RGB":
        img = img.convert("RGB")
    arr = np.asarray(img)
    if arr.shape != (height, width, 3):
        raise OrchardNavError(f"frame decodes to {arr.shape}, expected ({height}, {width}, 3)")
    return arr


def load_image_file(path: str, what: str | None = None) -> tuple[np.ndarray, bytes, str]:
    """Read an image file as RGB.

    Args:
        path: an image file (PNG, JPEG, … anything Pillow reads).
        what: how to name it in an error (defaults to the path).

    Returns:
        (image uint8 (H, W, 3) RGB, the file's bytes, its format as a codec name or ``""``
        when the bytes are not directly usable as a ``jpeg``/``png`` frame of RGB8).
    """
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise OrchardNavError(f"{what or path}: cannot read image ({exc.strerror})") from exc
    return decode_any(data, what or path)


def decode_any(data: bytes, what: str) -> tuple[np.ndarray, bytes, str]:
    """Decode encoded image bytes (any format Pillow reads) to RGB; see ``load_image_file``."""
    try:
        img = Image.open(io.BytesIO(data))
        img.load()
    except Exception as exc:  # Pillow raises many types for broken data
        raise OrchardNavError(f"{what}: not a readable image ({exc})") from exc
    fmt = (img.format or "").lower()
    direct = fmt in ("jpeg", "png") and img.mode == "RGB"
    if img.mode != "RGB":
        img = img.convert("RGB")
    return np.asarray(img), data, (fmt if direct else "")
