import pytest

from ffframework.datasets import cameras


def test_presets_shift_the_principal_point_to_pixel_centres():
    k = cameras.preset_intrinsics("tum_fr1", 640, 480)
    assert (k.fx, k.fy) == (517.3, 516.5)
    assert (k.cx, k.cy) == pytest.approx((319.1, 255.8))  # calibration values + 0.5
    replica = cameras.preset_intrinsics("replica", 1200, 680)
    assert (replica.cx, replica.cy) == (600.0, 340.0)  # the exact image centre


def test_preset_for_another_resolution_is_refused():
    with pytest.raises(ValueError, match="1200x680.*640x480"):
        cameras.preset_intrinsics("replica", 640, 480)
    with pytest.raises(KeyError, match="tum_fr2"):
        cameras.preset_intrinsics("kinect9", 640, 480)


def test_intrinsics_for_another_resolution_do_not_fit():
    with pytest.raises(ValueError, match="do not fit the 320x240"):
        cameras.to_intrinsics(525, 525, 319.5, 239.5, 320, 240, "camera-intrinsics.txt")
    with pytest.raises(ValueError, match="focal"):
        cameras.from_list([0, 1, 2, 3], 4, 4)
    with pytest.raises(ValueError, match=r"\[fx, fy, cx, cy\]"):
        cameras.from_list([1, 2, 3], 4, 4)
