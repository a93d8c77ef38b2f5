"""Start-up checks: what will the vehicle do if the companion dies or the link drops?

``check_px4(params)`` / ``check_ardupilot(params)`` take the parameter values read from the vehicle (``None``
for a parameter the vehicle did not return) and give a ``FailsafeReport``: one ``Finding`` per parameter
with a plain-language consequence, at level ``ok``, ``warn`` or ``refuse``. ``refuse`` means the setting
would leave the drone flying on with no one in control; ``FailsafeReport.enforce(override=False)`` raises
``FailsafeConfigError`` for those unless the operator overrides.

PX4: COM_OF_LOSS_T (offboard loss timeout, s), COM_OBL_RC_ACT (what to do then), GF_ACTION and the fence
distances. ArduPilot: GUID_TIMEOUT (guided velocity timeout, s), FS_GCS_ENABLE/FS_GCS_TIMEOUT, FENCE_ENABLE,
FENCE_ACTION.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

from companion.vehicle.errors import FailsafeConfigError

Level = Literal["ok", "warn", "refuse"]

#: The longest setpoint-loss timeout accepted: past it the vehicle keeps flying the last command.
MAX_SETPOINT_LOSS_TIMEOUT_S = 5.0

PX4_PARAMS = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST")
ARDUPILOT_PARAMS = ("GUID_TIMEOUT", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FENCE_ENABLE", "FENCE_ACTION")

PX4_OBL_ACTIONS = {
    0: "switch to Position mode (a pilot on RC must then fly it; without RC PX4 applies its RC-loss action)",
    1: "switch to Altitude mode (a pilot on RC must then fly it)",
    2: "switch to Manual mode (a pilot on RC must then fly it)",
    3: "Return to launch",
    4: "Land",
    5: "Hold (loiter) in place",
    6: "Terminate (motors off: it falls)",
    7: "Disarm (motors off: it falls if airborne)",
}
PX4_GF_ACTIONS = {0: "nothing", 1: "a warning only", 2: "Hold", 3: "Return", 4: "Terminate", 5: "Land"}
AP_FS_GCS = {
    0: "disabled",
    1: "RTL",
    2: "continue a mission in AUTO, else RTL",
    3: "SmartRTL or RTL",
    4: "SmartRTL or Land",
    5: "Land",
    6: "DO_LAND_START or RTL",
    7: "Brake or Land",
}
AP_FENCE_ACTIONS = {
    0: "report only",
    1: "RTL or Land",
    2: "always Land",
    3: "SmartRTL or RTL or Land",
    4: "Brake or Land",
    5: "SmartRTL or Land",
}


@dataclass(frozen=True)
class Finding:
    """One parameter's consequence."""

    level: Level
    param: str
    value: float | None
    text: str


@dataclass(frozen=True)
class FailsafeReport:
    """All findings for one vehicle."""

    autopilot: str
    findings: list[Finding] = field(default_factory=list)

    @property
    def refused(self) -> list[Finding]:
        """Findings that block start-up unless overridden."""
        return [f for f in self.findings if f.level == "refuse"]

    @property
    def warnings(self) -> list[Finding]:
        """Findings worth telling the operator."""
        return [f for f in self.findings if f.level == "warn"]

    def summary(self) -> str:
        """Human-readable, one line per finding."""
        lines = [f"{self.autopilot} failsafe configuration:"]
        lines += [f"  [{f.level}] {f.param} = {f.value}: {f.text}" for f in self.findings]
        return "\n".join(lines)

    def enforce(self, override: bool = False) -> None:
        """Raise ``FailsafeConfigError`` if anything is refused and not overridden."""
        if self.refused and not override:
            raise FailsafeConfigError(
                self.summary() + "\nrefusing to take control (set the parameters, or override explicitly)"
            )


def _int(v: float | None) -> int | None:
    return None if v is None else round(v)


def check_px4(params: Mapping[str, float | None]) -> FailsafeReport:
    """Findings for a PX4 vehicle."""
    out: list[Finding] = []
    loss_t = params.get("COM_OF_LOSS_T")
    if loss_t is None:
        out.append(
            Finding("refuse", "COM_OF_LOSS_T", None, "not readable: cannot tell when PX4 notices a dead companion")
        )
    elif loss_t > MAX_SETPOINT_LOSS_TIMEOUT_S:
        out.append(
            Finding(
                "refuse",
                "COM_OF_LOSS_T",
                loss_t,
                f"PX4 would keep flying the last setpoint for {loss_t:g} s after the companion stops "
                f"(at most {MAX_SETPOINT_LOSS_TIMEOUT_S:g} s accepted)",
            )
        )
    else:
        out.append(Finding("ok", "COM_OF_LOSS_T", loss_t, f"offboard loss is noticed after {loss_t:g} s"))
    act = _int(params.get("COM_OBL_RC_ACT"))
    if act is None or act not in PX4_OBL_ACTIONS:
        out.append(
            Finding(
                "refuse",
                "COM_OBL_RC_ACT",
                params.get("COM_OBL_RC_ACT"),
                "unknown offboard-loss action: cannot say what the vehicle will do",
            )
        )
    else:
        # motors off when the companion dies (6, 7) is refused; 5 (Hold) is what we ask for
        level: Level = "ok" if act in (3, 4, 5) else "refuse" if act in (6, 7) else "warn"
        advice = "" if act in (3, 4, 5) else " (set COM_OBL_RC_ACT = 5: Hold)"
        out.append(
            Finding(
                level,
                "COM_OBL_RC_ACT",
                float(act),
                f"on offboard loss the vehicle will {PX4_OBL_ACTIONS[act]}{advice}",
            )
        )
    gf = _int(params.get("GF_ACTION"))
    hor, ver = params.get("GF_MAX_HOR_DIST"), params.get("GF_MAX_VER_DIST")
    if gf is None:
        out.append(Finding("warn", "GF_ACTION", None, "geofence action not readable"))
    else:
        fenced = bool((hor or 0) > 0 or (ver or 0) > 0)
        level = "ok" if gf in (2, 3, 5) and fenced else "warn"
        limits = f"horizontal {hor or 0:g} m, vertical {ver or 0:g} m (0 = no limit)"
        out.append(
            Finding(
                level,
                "GF_ACTION",
                float(gf),
                f"on a geofence breach: {PX4_GF_ACTIONS.get(gf, 'unknown')}; {limits}",
            )
        )
    return FailsafeReport("PX4", out)


def check_ardupilot(params: Mapping[str, float | None]) -> FailsafeReport:
    """Findings for an ArduPilot Copter."""
    out: list[Finding] = []
    gt = params.get("GUID_TIMEOUT")
    if gt is None:
        out.append(
            Finding(
                "refuse",
                "GUID_TIMEOUT",
                None,
                "not readable: cannot tell when GUIDED stops a dead companion's command",
            )
        )
    elif gt <= 0 or gt > MAX_SETPOINT_LOSS_TIMEOUT_S:
        out.append(
            Finding(
                "refuse",
                "GUID_TIMEOUT",
                gt,
                f"GUIDED would keep flying the last velocity for {gt:g} s (accepted: 0 < t <= "
                f"{MAX_SETPOINT_LOSS_TIMEOUT_S:g} s)",
            )
        )
    else:
        out.append(
            Finding(
                "ok",
                "GUID_TIMEOUT",
                gt,
                f"without new velocity targets the vehicle stops after {gt:g} s and hovers in GUIDED",
            )
        )
    fs = _int(params.get("FS_GCS_ENABLE"))
    fs_t = params.get("FS_GCS_TIMEOUT")
    if fs is None or fs == 0:
        out.append(
            Finding(
                "warn",
                "FS_GCS_ENABLE",
                params.get("FS_GCS_ENABLE"),
                "GCS failsafe disabled: if the companion dies the vehicle hovers in GUIDED until a "
                "pilot, the battery failsafe or the fence acts",
            )
        )
    else:
        t = f" after {fs_t:g} s" if fs_t is not None else ""
        out.append(
            Finding("ok", "FS_GCS_ENABLE", float(fs), f"on ground-station loss{t}: {AP_FS_GCS.get(fs, 'unknown')}")
        )
    fe, fa = _int(params.get("FENCE_ENABLE")), _int(params.get("FENCE_ACTION"))
    if not fe:
        out.append(Finding("warn", "FENCE_ENABLE", params.get("FENCE_ENABLE"), "no geofence on the autopilot"))
    else:
        level: Level = "ok" if fa not in (None, 0) else "warn"
        out.append(
            Finding(
                level,
                "FENCE_ACTION",
                None if fa is None else float(fa),
                f"on a fence breach: {AP_FENCE_ACTIONS.get(fa, 'unknown') if fa is not None else 'unknown'}",
            )
        )
    return FailsafeReport("ArduPilot", out)
