"""Tag bitmaps from libapriltag decode with the real detector to the id they were made for."""

import numpy as np
import pytest

from arrc_bt import tags
from arrc_bt.perception import SafeDetector


@pytest.fixture(scope="module")
def detector():
    return SafeDetector(families=tags.FAMILY, quad_decimate=1.0)


def test_family_has_all_codes():
    assert tags.num_codes() == 2115


@pytest.mark.parametrize("tag_id", [0, 1, 5, 17, 42, 300, 1000, 2114])
def test_bitmap_decodes_to_its_id(detector, tag_id):
    img = np.pad(tags.tag_image(tag_id, px_per_module=6, margin_modules=1), 30, constant_values=255)
    found = detector.detect(img)
    assert [(d.tag_id, d.hamming) for d in found] == [(tag_id, 0)]


def test_tags_decode_on_a_dark_surface_without_margin(detector):
    # Objects carry the 9x9 tag without a quiet zone: the detector keys on the inner black ring.
    img = np.pad(tags.tag_image(77, px_per_module=5), 25, constant_values=60)
    assert [d.tag_id for d in detector.detect(img)] == [77]


def test_mirrored_tag_does_not_decode_as_itself(detector):
    img = np.pad(tags.tag_image(3, px_per_module=6, margin_modules=1)[:, ::-1], 30, constant_values=255)
    assert 3 not in [d.tag_id for d in detector.detect(img)]


def test_bitmaps_are_distinct_and_cached():
    a, b = tags.tag_bits(10), tags.tag_bits(11)
    assert a.shape == (9, 9) and set(np.unique(a)) <= {0, 255}
    assert not np.array_equal(a, b)
    assert tags.tag_bits(10) is not a and np.array_equal(tags.tag_bits(10), a)
    with pytest.raises(ValueError):
        a[0, 0] = 1  # shared cache must not be writable


def test_ring_structure_matches_the_pose_geometry():
    bits = tags.tag_bits(123)
    ring1 = np.concatenate([bits[1, 1:8], bits[7, 1:8], bits[1:8, 1], bits[1:8, 7]])
    ring2 = np.concatenate([bits[2, 2:7], bits[6, 2:7], bits[2:7, 2], bits[2:7, 6]])
    assert (ring1 == 0).all() and (ring2 == 255).all()


def test_pose_tag_size_gives_the_true_distance(detector):
    # A fronto-parallel tag 45 mm wide at 400 mm: pose with tag_size = 5/9 width recovers z = 400 mm.
    ppm, width_mm, z_mm = 8, 45.0, 400.0
    f = 9 * ppm * z_mm / width_mm
    tag = tags.tag_image(9, px_per_module=ppm)
    img = np.full((480, 640), 200, np.uint8)
    r0, c0 = 240 - tag.shape[0] // 2, 320 - tag.shape[1] // 2
    img[r0:r0 + tag.shape[0], c0:c0 + tag.shape[1]] = tag
    cx = c0 + tag.shape[1] / 2 - 0.5  # OpenCV convention: pixel centres at integers
    cy = r0 + tag.shape[0] / 2 - 0.5
    (det,) = detector.detect(img, estimate_tag_pose=True, camera_params=(f, f, cx + 0.5, cy + 0.5),
                             tag_size=tags.pose_tag_size_mm(width_mm) / 1000.0)
    assert det.tag_id == 9
    assert det.pose_t[2, 0] * 1000 == pytest.approx(z_mm, abs=2.0)
    assert abs(det.pose_t[0, 0]) * 1000 < 1.0 and abs(det.pose_t[1, 0]) * 1000 < 1.0


def test_bad_ids_and_sizes_are_refused():
    with pytest.raises(ValueError, match="2114"):
        tags.tag_bits(2115)
    with pytest.raises(ValueError):
        tags.tag_bits(-1)
    with pytest.raises(ValueError):
        tags.tag_image(1, px_per_module=0)
    with pytest.raises(ValueError):
        tags.pose_tag_size_mm(0.0)
    assert tags.pose_tag_size_mm(45.0) == pytest.approx(25.0)
