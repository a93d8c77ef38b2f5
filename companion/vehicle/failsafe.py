"""Start-up checks: what will the vehicle do if the companion dies or the link drops?

``check_px4(params)`` / ``check_ardupilot(params)`` take the parameter values as the vehicle holds them
(``VehicleLink.read_params`` decodes PARAM_VALUE by its type and the autopilot's encoding; ``None`` for a
parameter the vehicle did not return) and give a ``FailsafeReport``: one ``Finding`` per parameter with a
plain-language consequence, at level ``ok``, ``warn`` or ``refuse``. ``refuse`` means the setting would
leave the drone flying on with no one in control, or would stop its motors in the air;
``FailsafeReport.enforce(override=...)`` raises ``FailsafeConfigError`` naming every refused parameter and its
value, unless each is overridden by name.

Refused on PX4 (values from PX4's parameter metadata, v1.14-v1.16: ``src/modules/commander/commander_params.c``,
``src/modules/navigator/geofence_params.c``): COM_OF_LOSS_T above 5 s or unreadable; COM_OBL_RC_ACT 6
(Terminate), 7 (Disarm), any value PX4 does not define, or unreadable; GF_ACTION 4 (Terminate); NAV_RCL_ACT
5 / 6 where RC loss can fire in OFFBOARD; NAV_DLL_ACT 5 / 6. Refused on ArduPilot: GUID_TIMEOUT outside
(0, 5] s or unreadable; BATT_FS_LOW_ACT 5 (Terminate).

PX4: COM_OF_LOSS_T (offboard loss timeout, s), COM_OBL_RC_ACT (what to do then), GF_ACTION and the fence
distances, NAV_RCL_ACT with COM_RC_IN_MODE / COM_RCL_EXCEPT, NAV_DLL_ACT with COM_DL_LOSS_T / COM_DLL_EXCEPT
(v1.16), COM_FAIL_ACT_T. ArduPilot: GUID_TIMEOUT (guided velocity timeout, s), FS_GCS_ENABLE / FS_GCS_TIMEOUT
/ SYSID_MYGCS, BATT_FS_LOW_ACT, FS_THR_ENABLE / FS_OPTIONS, FENCE_ENABLE, FENCE_ACTION. The table these
implement is docs/safety.md's ("The companion dies", "RC and data-link failsafes").
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import Literal

from companion.vehicle.errors import FailsafeConfigError

Level = Literal["ok", "warn", "refuse"]

#: The longest setpoint-loss timeout accepted: past it the vehicle keeps flying the last command.
MAX_SETPOINT_LOSS_TIMEOUT_S = 5.0

PX4_PARAMS = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST",
              "NAV_RCL_ACT", "COM_RC_IN_MODE", "COM_RCL_EXCEPT", "NAV_DLL_ACT", "COM_DL_LOSS_T", "COM_DLL_EXCEPT",
              "COM_FAIL_ACT_T")
ARDUPILOT_PARAMS = ("GUID_TIMEOUT", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FENCE_ENABLE", "FENCE_ACTION",
                    "FS_THR_ENABLE", "FS_OPTIONS", "SYSID_MYGCS", "BATT_FS_LOW_ACT")

#: COM_OBL_RC_ACT (PX4 v1.14-v1.16; 2 is "Manual" in older metadata, "Stabilized" since PR #23544, 2024)
PX4_OBL_ACTIONS = {
    0: "switch to Position mode (a pilot on RC must then fly it; with no RC PX4 before PR #26289 hovers in "
       "Position mode with no one in control, newer PX4 applies NAV_RCL_ACT)",
    1: "switch to Altitude mode (a pilot on RC must then fly it)",
    2: "switch to Stabilized (Manual) mode (a pilot on RC must then fly it)",
    3: "Return to launch",
    4: "Land",
    5: "Hold (loiter) in place",
    6: "Terminate (motors off: it falls)",
    7: "Disarm (motors off: it falls if airborne)",
}
PX4_OBL_REFUSED = (6, 7)  # motors off in the air when the companion dies
#: GF_ACTION
PX4_GF_ACTIONS = {0: "nothing", 1: "a warning only", 2: "Hold", 3: "Return", 4: "Terminate (motors off: it falls)",
                  5: "Land"}
PX4_GF_REFUSED = (4,)
#: NAV_RCL_ACT / NAV_DLL_ACT (failsafe.cpp fromNavDllOrRclActParam; 0 is "disabled" for NAV_DLL_ACT only)
PX4_LINK_LOSS_ACTIONS = {1: "Hold", 2: "Return", 3: "Land", 5: "Terminate (motors off: it falls)",
                         6: "Disarm (motors off: it falls if airborne)"}
PX4_LINK_LOSS_REFUSED = (5, 6)
#: COM_RC_IN_MODE 4: stick input disabled; COM_RCL_EXCEPT / COM_DLL_EXCEPT bit 2: Offboard excepted
PX4_RC_IN_MODE_DISABLED = 4
PX4_EXCEPT_OFFBOARD = 1 << 2
AP_FS_THR = {
    1: "RTL",
    3: "Land",
    4: "SmartRTL or RTL",
    5: "SmartRTL or Land",
    6: "DO_LAND_START or RTL",
    7: "Brake or Land",
}
#: FS_OPTIONS bit 2: continue in GUIDED on RC loss
AP_FS_OPTION_RC_CONTINUE_IF_GUIDED = 1 << 2
AP_BATT_FS_LOW = {
    0: "a warning only",
    1: "Land",
    2: "RTL",
    3: "SmartRTL or RTL",
    4: "SmartRTL or Land",
    5: "Terminate (motors off: it falls)",
    6: "DO_LAND_START or RTL",
    7: "Brake or Land",
}
AP_BATT_FS_LOW_REFUSED = (5,)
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
    value: float | None  # as the vehicle holds it (an int for an integer parameter); None: not read
    text: str

    @property
    def value_text(self) -> str:
        """The value as read: ``7`` for an integer, ``1.5`` for a float, ``unreadable`` for None."""
        return _value_text(self.value)

    def line(self) -> str:
        """``NAME = VALUE: consequence``."""
        return f"{self.param} = {self.value_text}: {self.text}"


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
        lines += [f"  [{f.level}] {f.line()}" for f in self.findings]
        return "\n".join(lines)

    def enforce(self, override: bool | Collection[str] = ()) -> list[Finding]:
        """Raise ``FailsafeConfigError`` naming every refused finding whose parameter is not in ``override``
        (``True`` overrides all: for tools and tests that fly on purpose). Returns the overridden ones."""
        overridden = [f for f in self.refused if override is True or (override and f.param in override)]
        blocking = [f for f in self.refused if f not in overridden]
        if blocking:
            raise FailsafeConfigError(self.autopilot, blocking, self.summary())
        return overridden


def _value_text(v: float | None) -> str:
    if v is None:
        return "unreadable"
    if isinstance(v, int) or (math.isfinite(v) and float(v).is_integer()):
        return str(int(v))
    return f"{v:g}"


def _int(v: float | None) -> int | None:
    """An integer parameter's value; None if unread or not an integer (it then matches no known action)."""
    if v is None or not math.isfinite(v) or not float(v).is_integer():
        return None
    return int(v)


def check_px4(params: Mapping[str, float | None]) -> FailsafeReport:
    """Findings for a PX4 vehicle."""
    out: list[Finding] = []
    loss_t = params.get("COM_OF_LOSS_T")
    if loss_t is None:
        out.append(
            Finding("refuse", "COM_OF_LOSS_T", None, "not readable: cannot tell when PX4 notices a dead companion")
        )
    elif not math.isfinite(loss_t) or loss_t > MAX_SETPOINT_LOSS_TIMEOUT_S:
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
                "not an offboard-loss action PX4 defines (0-7): cannot say what the vehicle will do"
                if params.get("COM_OBL_RC_ACT") is not None
                else "not readable: cannot say what the vehicle will do when the companion dies",
            )
        )
    else:
        # 5 (Hold) is what we ask for
        level: Level = "ok" if act in (3, 4, 5) else "refuse" if act in PX4_OBL_REFUSED else "warn"
        advice = "" if act in (3, 4, 5) else " (set COM_OBL_RC_ACT = 5: Hold)"
        out.append(
            Finding(
                level,
                "COM_OBL_RC_ACT",
                act,
                f"on offboard loss the vehicle will {PX4_OBL_ACTIONS[act]}{advice}",
            )
        )
    gf = _int(params.get("GF_ACTION"))
    hor, ver = params.get("GF_MAX_HOR_DIST"), params.get("GF_MAX_VER_DIST")
    if gf is None:
        out.append(Finding("warn", "GF_ACTION", params.get("GF_ACTION"), "geofence action not readable or unknown"))
    else:
        fenced = bool((hor or 0) > 0 or (ver or 0) > 0)
        level = "refuse" if gf in PX4_GF_REFUSED else "ok" if gf in (2, 3, 5) and fenced else "warn"
        limits = f"horizontal {hor or 0:g} m, vertical {ver or 0:g} m (0 = no limit)"
        advice = " (set GF_ACTION = 2: Hold, 3: Return or 5: Land)" if level == "refuse" else ""
        out.append(
            Finding(
                level,
                "GF_ACTION",
                gf,
                f"on a geofence breach: {PX4_GF_ACTIONS.get(gf, 'unknown')}; {limits}{advice}",
            )
        )
    out += _px4_link_losses(params)
    return FailsafeReport("PX4", out)


def _px4_link_losses(params: Mapping[str, float | None]) -> list[Finding]:
    """RC loss (NAV_RCL_ACT), data-link loss (NAV_DLL_ACT) and the delay before both (COM_FAIL_ACT_T)."""
    out: list[Finding] = []
    delay = params.get("COM_FAIL_ACT_T")
    hold_first = f" after a Hold of COM_FAIL_ACT_T = {delay:g} s" if delay and delay > 0.1 else ""
    rc_mode, rcl_except = _int(params.get("COM_RC_IN_MODE")), _int(params.get("COM_RCL_EXCEPT")) or 0
    rcl = _int(params.get("NAV_RCL_ACT"))
    if rc_mode == PX4_RC_IN_MODE_DISABLED:
        out.append(Finding("ok", "COM_RC_IN_MODE", rc_mode, "stick input disabled: no RC-loss failsafe"))
    elif rcl_except & PX4_EXCEPT_OFFBOARD:
        out.append(Finding("ok", "COM_RCL_EXCEPT", rcl_except, "RC loss is ignored in OFFBOARD"))
    elif rcl is None or rcl not in PX4_LINK_LOSS_ACTIONS:
        out.append(Finding("warn", "NAV_RCL_ACT", params.get("NAV_RCL_ACT"),
                           "not an RC-loss action PX4 defines, or not readable: cannot say what a lost "
                           "transmitter does"))
    else:
        level: Level = "refuse" if rcl in PX4_LINK_LOSS_REFUSED else "ok"
        advice = " (set NAV_RCL_ACT = 1: Hold, or COM_RCL_EXCEPT bit 2 to keep OFFBOARD)" if level == "refuse" else ""
        out.append(Finding(level, "NAV_RCL_ACT", rcl,
                           f"a transmitter that was on at or after arming and is lost for COM_RC_LOSS_T ends "
                           f"OFFBOARD: {PX4_LINK_LOSS_ACTIONS[rcl]}{hold_first if rcl in (2, 3) else ''}; "
                           f"without a transmitter at arming PX4 has no RC-loss failsafe{advice}"))
    dll = _int(params.get("NAV_DLL_ACT"))
    dl_t = params.get("COM_DL_LOSS_T")
    dll_except = _int(params.get("COM_DLL_EXCEPT")) or 0  # v1.16 on; None before
    if dll == 0:
        out.append(Finding("ok", "NAV_DLL_ACT", dll, "no data-link failsafe: losing the ground station changes "
                                                     "nothing"))
    elif dll is None or dll not in PX4_LINK_LOSS_ACTIONS:
        out.append(Finding("warn", "NAV_DLL_ACT", params.get("NAV_DLL_ACT"),
                           "not a data-link-loss action PX4 defines, or not readable: cannot say what losing "
                           "the ground station does"))
    elif dll_except & PX4_EXCEPT_OFFBOARD:
        out.append(Finding("ok", "COM_DLL_EXCEPT", dll_except, "data-link loss is ignored in OFFBOARD"))
    else:
        after = f" for COM_DL_LOSS_T = {dl_t:g} s" if dl_t is not None else ""
        level = "refuse" if dll in PX4_LINK_LOSS_REFUSED else "warn"
        out.append(Finding(level, "NAV_DLL_ACT", dll,
                           f"needs a ground station (a MAV_TYPE_GCS heartbeat; the companion's does not count): "
                           f"without one PX4 refuses to arm, and losing it{after} ends OFFBOARD: "
                           f"{PX4_LINK_LOSS_ACTIONS[dll]}{hold_first if dll in (2, 3) else ''}"
                           + (" (set NAV_DLL_ACT = 0, 1, 2 or 3)" if level == "refuse" else "")))
    if delay is not None:
        out.append(Finding("ok", "COM_FAIL_ACT_T", delay,
                           f"RC, data-link and geofence failsafes hold {delay:g} s before they return or land; "
                           "offboard loss is not delayed: the companion's response time is COM_OF_LOSS_T"
                           if delay > 0.1 else "failsafes act at once (no Hold first)"))
    return out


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
    elif not math.isfinite(gt) or gt <= 0 or gt > MAX_SETPOINT_LOSS_TIMEOUT_S:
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
    my_gcs = _int(params.get("SYSID_MYGCS"))
    gcs = f"a ground station of system id SYSID_MYGCS = {my_gcs}" if my_gcs is not None else "its ground station"
    batt = _int(params.get("BATT_FS_LOW_ACT"))
    batt_text = AP_BATT_FS_LOW.get(batt, "unknown") if batt is not None else "not readable"
    if fs is None or fs == 0:
        out.append(
            Finding(
                "warn",
                "FS_GCS_ENABLE",
                params.get("FS_GCS_ENABLE"),
                "GCS failsafe disabled: if the companion dies the vehicle stops (GUID_TIMEOUT) and hovers in "
                "GUIDED until a pilot, the fence or the battery failsafe acts; with no transmitter that is "
                f"the battery: BATT_FS_LOW_ACT = {_value_text(batt)} ({batt_text})",
            )
        )
    else:
        t = f" for FS_GCS_TIMEOUT = {fs_t:g} s" if fs_t is not None else ""
        level: Level = "ok" if fs in AP_FS_GCS else "warn"
        out.append(
            Finding(level, "FS_GCS_ENABLE", fs,
                    f"{gcs} must stay connected: once heard, its silence{t} ends GUIDED: "
                    f"{AP_FS_GCS.get(fs, 'unknown action')}; only that system's heartbeats count, not the "
                    "companion's")
        )
    if batt is not None:
        level = "refuse" if batt in AP_BATT_FS_LOW_REFUSED else "warn" if batt == 0 else "ok"
        out.append(Finding(level, "BATT_FS_LOW_ACT", batt, f"on a low battery: {batt_text}"
                           + (" (set BATT_FS_LOW_ACT = 1: Land, or 2: RTL)" if level != "ok" else "")))
    thr, options = _int(params.get("FS_THR_ENABLE")), _int(params.get("FS_OPTIONS")) or 0
    if thr == 0:
        out.append(Finding("ok", "FS_THR_ENABLE", thr, "no RC failsafe: flown without a transmitter"))
    elif thr is None:
        out.append(Finding("warn", "FS_THR_ENABLE", None, "not readable: cannot say what a lost transmitter does"))
    else:
        on_loss = ("continues in GUIDED (FS_OPTIONS bit 2)" if options & AP_FS_OPTION_RC_CONTINUE_IF_GUIDED
                   else f"ends GUIDED: {AP_FS_THR.get(thr, 'unknown action')}")
        out.append(Finding("warn", "FS_THR_ENABLE", thr,
                           "needs a transmitter: without one ArduPilot refuses to arm (\"PreArm: RC not found\"); "
                           f"losing it for RC_FS_TIMEOUT {on_loss}; flown without a transmitter, set "
                           "FS_THR_ENABLE = 0"))
    fe, fa = _int(params.get("FENCE_ENABLE")), _int(params.get("FENCE_ACTION"))
    if not fe:
        out.append(Finding("warn", "FENCE_ENABLE", params.get("FENCE_ENABLE"), "no geofence on the autopilot"))
    else:
        level = "ok" if fa in AP_FENCE_ACTIONS and fa != 0 else "warn"
        out.append(
            Finding(
                level,
                "FENCE_ACTION",
                fa,
                f"on a fence breach: {AP_FENCE_ACTIONS.get(fa, 'unknown') if fa is not None else 'unknown'}",
            )
        )
    return FailsafeReport("ArduPilot", out)
