"""PX4's failsafe framework (v1.14-v1.16), for the conditions the model has: offboard loss, RC loss,
data-link loss and the geofence.

From ``src/modules/commander/failsafe/framework.cpp`` (``checkFailsafe``, ``removeAction``,
``getSelectedAction``, ``clearDelayIfNeeded``) and ``failsafe.cpp`` (``checkStateAndMode``,
``fromNavDllOrRclActParam``, ``fromGfActParam``, ``fromOffboardLossActParam``, ``checkModeFallback``):

- every condition that holds registers an action; the worst one is flown, in place of the mode the user
  (pilot, ground station or companion) last selected, the *user-intended mode*;
- an action that allows "Auto" takeover (RC loss, data-link loss, geofence) starts a delay of
  COM_FAIL_ACT_T s, flown as Hold, before RTL or Land; Disarm and Terminate are never delayed; offboard
  loss is a mode fallback that allows takeover "Always" and starts no delay;
- a mode switch while an action is flown is a user takeover: the user's mode is flown until the
  conditions clear;
- when a condition clears its action goes (Hold, Position fallbacks), or stays until a mode change or
  disarm (RTL; Land since v1.15): with no action left the user-intended mode is flown again, so a
  vehicle that lost offboard setpoints returns to OFFBOARD when they resume.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class Action(IntEnum):
    """framework.h ``Action``, in order of severity (the worst registered action is flown)."""

    NONE = 0
    WARN = 1
    FALLBACK_POSCTRL = 2
    FALLBACK_ALTCTRL = 3
    FALLBACK_STAB = 4
    HOLD = 5
    RTL = 6
    LAND = 7
    DESCEND = 8
    DISARM = 9
    TERMINATE = 10


#: the mode each action flies (Stabilized is flown as Position here: the model has no Stabilized flight)
ACTION_MODE = {Action.FALLBACK_POSCTRL: "POSCTL", Action.FALLBACK_ALTCTRL: "ALTCTL",
               Action.FALLBACK_STAB: "POSCTL", Action.HOLD: "AUTO.LOITER", Action.RTL: "AUTO.RTL",
               Action.LAND: "AUTO.LAND", Action.DESCEND: "AUTO.LAND"}
MOTORS_OFF = (Action.DISARM, Action.TERMINATE)
TAKEOVER_ACTIONS = (Action.HOLD, Action.RTL, Action.LAND, Action.DESCEND)  # actionAllowsUserTakeover


@dataclass(frozen=True)
class ActionOptions:
    """One condition's action: what, whether a mode switch takes over ("auto" starts the delay), and
    whether it clears with its condition."""

    action: Action
    takeover: str = "auto"  # "auto" | "always" | "never"
    clears_with_condition: bool = True


_NONE = ActionOptions(Action.NONE)
_NAV_DLL_OR_RCL = {
    1: ActionOptions(Action.HOLD),
    2: ActionOptions(Action.RTL, clears_with_condition=False),
    3: ActionOptions(Action.LAND, clears_with_condition=False),
    5: ActionOptions(Action.TERMINATE, "never", False),
    6: ActionOptions(Action.DISARM, "never"),
}
_GF = {
    1: ActionOptions(Action.WARN),
    2: ActionOptions(Action.HOLD),
    3: ActionOptions(Action.RTL, clears_with_condition=False),
    4: ActionOptions(Action.TERMINATE, "never", False),
    5: ActionOptions(Action.LAND, clears_with_condition=False),
}
_OFFBOARD_LOSS = {value: ActionOptions(action, "never" if action in MOTORS_OFF else "always") for value, action in {
    0: Action.FALLBACK_POSCTRL, 1: Action.FALLBACK_ALTCTRL, 2: Action.FALLBACK_STAB, 3: Action.RTL,
    4: Action.LAND, 5: Action.HOLD, 6: Action.TERMINATE, 7: Action.DISARM}.items()}


def from_nav_dll_or_rcl_act(value: int) -> ActionOptions:
    """failsafe.cpp ``fromNavDllOrRclActParam`` (v1.15: Land also waits for a mode change)."""
    return _NAV_DLL_OR_RCL.get(value, _NONE)


def from_gf_act(value: int) -> ActionOptions:
    """failsafe.cpp ``fromGfActParam``."""
    return _GF.get(value, _NONE)


def from_offboard_loss_act(value: int) -> ActionOptions:
    """failsafe.cpp ``fromOffboardLossActParam``: a mode fallback, taken over "always", never delayed;
    an undefined value falls back to Position."""
    return _OFFBOARD_LOSS.get(value, _OFFBOARD_LOSS[0])


@dataclass
class _Registered:
    options: ActionOptions
    failing: bool = True


class FailsafeFramework:
    """Which action PX4 flies now, from the conditions that hold. Call ``update`` once per step."""

    def __init__(self) -> None:
        self._actions: dict[str, _Registered] = {}
        self._delay_until: float | None = None  # sim s: the delayed Hold ends then
        self._user_takeover = False
        self.selected = Action.NONE
        self.delayed: Action = Action.NONE  # the action the delayed Hold stands in for

    @property
    def in_failsafe(self) -> bool:
        """An action beyond a warning is flown (vehicle_status.failsafe)."""
        return self.selected > Action.WARN

    def user_mode_switch(self) -> None:
        """The user selected a mode: while an action that allows it is flown, that is a takeover."""
        if self.selected in TAKEOVER_ACTIONS and self._takeover_allowed():
            self._user_takeover = True
            self._delay_until = None

    def disarmed(self) -> None:
        self._actions.clear()
        self._user_takeover = False
        self._delay_until = None
        self.selected = self.delayed = Action.NONE

    def _takeover_allowed(self) -> bool:
        return all(r.options.takeover != "never" for r in self._actions.values())

    def update(self, t: float, conditions: dict[str, tuple[bool, ActionOptions]], delay_s: float) -> Action:
        """``conditions``: cause -> (holds now, its action). Returns the action to fly (NONE: the user's mode)."""
        for cause, (holds, options) in conditions.items():
            reg = self._actions.get(cause)
            if holds and options.action != Action.NONE:
                if reg is None or not reg.failing:
                    self._actions[cause] = _Registered(options)
                    if options.takeover == "auto" and delay_s > 0.1 and options.action != Action.WARN \
                            and self._delay_until is None and self.selected <= Action.HOLD:
                        self._delay_until = t + delay_s
            elif reg is not None and reg.failing:
                if reg.options.clears_with_condition:
                    del self._actions[cause]
                else:
                    reg.failing = False
        if not self._actions:
            self._user_takeover = False
            self._delay_until = None
            self.selected = self.delayed = Action.NONE
            return Action.NONE
        worst = max(r.options.action for r in self._actions.values())
        self.delayed = Action.NONE
        if self._delay_until is not None and t >= self._delay_until:
            self._delay_until = None
        if self._delay_until is not None and not self._user_takeover and worst not in MOTORS_OFF:
            self.delayed, worst = worst, Action.HOLD
        if self._user_takeover and worst in TAKEOVER_ACTIONS:
            worst = Action.WARN
        self.selected = worst
        return worst

    def mode_changed_by_user(self) -> None:
        """A mode change clears the actions that wait for one (ClearCondition::OnModeChangeOrDisarm)."""
        for cause in [c for c, r in self._actions.items() if not r.failing]:
            del self._actions[cause]
