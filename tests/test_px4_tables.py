"""PX4's mode numbers, held against those seen on a real PX4 SITL (shared reference, sec. 10)."""

import pytest

from swarm_mavlink import px4


def test_custom_mode_packs_sub_above_main_as_px4_does():
    assert px4.OFFBOARD == 6 << 16 == 393216
    assert px4.AUTO_LOITER == (3 << 24) | (4 << 16) == 50593792
    assert px4.AUTO_TAKEOFF == (2 << 24) | (4 << 16)
    assert px4.AUTO_LAND == (6 << 24) | (4 << 16)
    assert px4.AUTO_RTL == (5 << 24) | (4 << 16)
    assert px4.POSCTL == 3 << 16


def test_split_inverts_custom_mode_for_every_named_mode():
    for mode, name in px4.MODE_NAMES.items():
        assert px4.custom_mode(*px4.split(mode)) == mode, name
        assert px4.MODE_NUMBERS[name] == mode
    assert px4.split(px4.AUTO_LOITER) == (px4.MAIN_AUTO, px4.SUB_LOITER)


@pytest.mark.parametrize(("main", "sub"), [(-1, 0), (256, 0), (4, 300)])
def test_a_mode_outside_a_byte_is_refused(main, sub):
    with pytest.raises(ValueError, match="bytes"):
        px4.custom_mode(main, sub)
