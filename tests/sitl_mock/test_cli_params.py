"""``sitl_mock --param``: NAME=VALUE for every vehicle, I:NAME=VALUE for vehicle I alone."""

from __future__ import annotations

import click
import pytest

from sitl_mock.cli import _parse_params


def test_every_vehicle_and_one_vehicle_overrides() -> None:
    got = _parse_params(("com_obl_rc_act=5", "1:COM_OBL_RC_ACT=7", "2:GF_ACTION=4"), 3)
    assert got == [{"COM_OBL_RC_ACT": 5.0}, {"COM_OBL_RC_ACT": 7.0}, {"COM_OBL_RC_ACT": 5.0, "GF_ACTION": 4.0}]
    assert _parse_params((), 2) == [{}, {}]


@pytest.mark.parametrize(("item", "says"), [("COM_OBL_RC_ACT", "expected NAME=VALUE"),
                                            ("3:COM_OBL_RC_ACT=7", "instance must be 0..2"),
                                            ("x:COM_OBL_RC_ACT=7", "instance must be 0..2"),
                                            ("COM_OBL_RC_ACT=seven", "'seven' is not a number")])
def test_bad_overrides_are_refused_naming_the_item(item: str, says: str) -> None:
    with pytest.raises(click.BadParameter, match=says):
        _parse_params((item,), 3)
