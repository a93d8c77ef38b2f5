"""The start-up failsafe check's PX4 offboard-loss action (``companion.vehicle.failsafe.check_px4``)."""

from __future__ import annotations

import pytest


@pytest.mark.parametrize(("act", "level"), [(5, "ok"), (3, "ok"), (0, "warn"), (6, "refuse"), (7, "refuse")])
def test_px4_offboard_loss_action_hold_is_asked_for_and_motors_off_refused(act: int, level: str) -> None:
    from companion.vehicle.failsafe import check_px4

    r = check_px4({"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": float(act), "GF_ACTION": 2.0, "GF_MAX_HOR_DIST": 500.0})
    f = next(f for f in r.findings if f.param == "COM_OBL_RC_ACT")
    assert f.level == level, f
    assert ("COM_OBL_RC_ACT = 5" in f.text) == (level != "ok")
