"""AprilTag tagStandard41h12 bitmaps and tag geometry, with no download.

The simulator textures its objects with these bitmaps and perception tests draw them into synthetic
images, so both must be the codes the detector really decodes. They come from the ``libapriltag`` shared
library shipped inside the pupil-apriltags wheel (``tagStandard41h12_create`` + ``apriltag_to_image``),
called through ctypes with the struct layouts of ``pupil_apriltags.bindings`` (pinned in pyproject.toml,
because those layouts are that package's private detail).

Geometry of tagStandard41h12 (9x9 modules): ring 0 holds data bits, ring 1 is black, ring 2 is white and
the centre 3x3 holds data. The detector finds the inner edge of the black ring, so the pose ``tag_size``
is 5/9 of the printed width (passing the full width gives a 1.8x scale error).
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

import numpy as np

FAMILY = "tagStandard41h12"
#: Modules across the whole tag (the printed width).
TOTAL_MODULES = 9
#: Modules across the square the detector's pose refers to (inner edge of the black ring).
POSE_MODULES = 5


def pose_tag_size_mm(printed_width_mm: float) -> float:
    """The ``tag_size`` for pose estimation of a tag printed ``printed_width_mm`` wide (5/9 of it)."""
    if not printed_width_mm > 0:
        raise ValueError(f"printed tag width must be > 0 mm, got {printed_width_mm}")
    return printed_width_mm * POSE_MODULES / TOTAL_MODULES


def module_mm(printed_width_mm: float) -> float:
    """Edge of one module (bit cell) of a tag printed ``printed_width_mm`` wide."""
    return printed_width_mm / TOTAL_MODULES


def tag_corners_mm(printed_width_mm: float) -> np.ndarray:
    """Corners of the pose square in the tag frame (z out of the tag, x right, y up as printed), (4, 3) mm.

    Ordered like the detector's corners for an upright tag seen from the front: bottom-left, bottom-right,
    top-right, top-left (counter-clockwise in the tag plane).
    """
    h = pose_tag_size_mm(printed_width_mm) / 2.0
    return np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])


# ------------------------------------------------------------------------------------------ the library


class _Family(ctypes.Structure):
    """``apriltag_family_t``; the same layout as ``pupil_apriltags.bindings._ApriltagFamily``."""

    _fields_ = [
        ("ncodes", ctypes.c_uint32),
        ("codes", ctypes.POINTER(ctypes.c_uint64)),
        ("width_at_border", ctypes.c_int),
        ("total_width", ctypes.c_int),
        ("reversed_border", ctypes.c_bool),
        ("nbits", ctypes.c_uint32),
        ("bit_x", ctypes.POINTER(ctypes.c_uint32)),
        ("bit_y", ctypes.POINTER(ctypes.c_uint32)),
        ("h", ctypes.c_int32),
        ("name", ctypes.c_char_p),
    ]


class _ImageU8(ctypes.Structure):
    _fields_ = [
        ("width", ctypes.c_int),
        ("height", ctypes.c_int),
        ("stride", ctypes.c_int),
        ("buf", ctypes.POINTER(ctypes.c_uint8)),
    ]


def _library_path() -> Path:
    import pupil_apriltags

    root = Path(pupil_apriltags.__file__).resolve().parent
    for sub in ("lib", "lib64"):
        for pattern in ("libapriltag*.so*", "libapriltag*.dylib", "*apriltag*.dll"):
            hits = sorted((root / sub).glob(pattern))
            if hits:
                return hits[0]
    raise RuntimeError(f"no libapriltag shared library found inside {root}")


@functools.lru_cache(maxsize=1)
def _family() -> tuple[ctypes.CDLL, ctypes._Pointer]:
    lib = ctypes.CDLL(str(_library_path()))
    lib.tagStandard41h12_create.restype = ctypes.POINTER(_Family)
    lib.tagStandard41h12_create.argtypes = []
    lib.apriltag_to_image.restype = ctypes.POINTER(_ImageU8)
    lib.apriltag_to_image.argtypes = [ctypes.POINTER(_Family), ctypes.c_uint32]
    lib.image_u8_destroy.restype = None
    lib.image_u8_destroy.argtypes = [ctypes.POINTER(_ImageU8)]
    fam = lib.tagStandard41h12_create()
    if not fam:
        raise RuntimeError("tagStandard41h12_create returned NULL")
    if fam.contents.total_width != TOTAL_MODULES or fam.contents.width_at_border != POSE_MODULES:
        raise RuntimeError(
            f"unexpected {FAMILY} geometry from {_library_path()}: total_width "
            f"{fam.contents.total_width}, width_at_border {fam.contents.width_at_border}"
        )
    return lib, fam  # kept for the life of the process: the family is small and immutable


def num_codes() -> int:
    """How many distinct ids the family has (2115)."""
    return int(_family()[1].contents.ncodes)


@functools.lru_cache(maxsize=4096)
def _bits(tag_id: int) -> bytes:
    lib, fam = _family()
    img = lib.apriltag_to_image(fam, ctypes.c_uint32(tag_id))
    if not img:
        raise RuntimeError(f"apriltag_to_image returned NULL for id {tag_id}")
    try:
        w, h, stride = img.contents.width, img.contents.height, img.contents.stride
        raw = np.ctypeslib.as_array(img.contents.buf, shape=(h * stride,))
        out = raw.reshape(h, stride)[:, :w].copy()
    finally:
        lib.image_u8_destroy(img)
    return out.tobytes()


def tag_bits(tag_id: int) -> np.ndarray:
    """The 9x9 module bitmap of ``tag_id`` (uint8, 0 = black, 255 = white), as printed (not mirrored).

    Raises:
        ValueError: ``tag_id`` is not a code of the family.
    """
    if isinstance(tag_id, bool) or not isinstance(tag_id, (int, np.integer)):
        raise ValueError(f"tag id must be an integer, got {tag_id!r}")
    n = num_codes()
    if not 0 <= int(tag_id) < n:
        raise ValueError(f"{FAMILY} tag id must be in [0, {n - 1}], got {tag_id}")
    bits = np.frombuffer(_bits(int(tag_id)), dtype=np.uint8).reshape(TOTAL_MODULES, TOTAL_MODULES)
    bits = bits.copy()
    bits.setflags(write=False)
    return bits


def tag_image(tag_id: int, px_per_module: int = 10, margin_modules: int = 0) -> np.ndarray:
    """The tag as a greyscale image (uint8), ``px_per_module`` pixels per module, nearest-neighbour.

    Args:
        tag_id: id in the tagStandard41h12 family.
        px_per_module: pixels per module (>= 1).
        margin_modules: white quiet zone added around the tag, in modules.

    Returns:
        ``(S, S)`` uint8 with ``S = (9 + 2 * margin_modules) * px_per_module``; row 0 is the top of the tag.
    """
    if px_per_module < 1:
        raise ValueError(f"px_per_module must be >= 1, got {px_per_module}")
    if margin_modules < 0:
        raise ValueError(f"margin_modules must be >= 0, got {margin_modules}")
    bits = tag_bits(tag_id)
    if margin_modules:
        bits = np.pad(bits, margin_modules, constant_values=255)
    return np.kron(bits, np.ones((px_per_module, px_per_module), dtype=np.uint8))
