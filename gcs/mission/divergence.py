"""Divergence: a vehicle that does not follow its commands is taken out of the swarm.

Divergence: over the last ``DIVERGE_S`` of mission time it was commanded to
move more than ``DIVERGE_MIN_M`` horizontally but covered less than a quarter
of that along the commanded way (a slow, saturated vehicle still passes), or
it left GUIDED (a pilot took over, a failsafe fired). Only the horizontal way
is judged: vertical speed answers slowly by design (ArduCopter limits the
vertical acceleration, our stabilizer to 1 m/s^2), and in a large swarm the
law's vertical command turns over faster than any vehicle follows it (found
by the 100-vehicle soak); the geofence's floor and ceiling bound altitude.
The mission holds such a vehicle, logs an ERROR event, and the others re-form
without it (:mod:`gcs.mission.mission`). A vehicle that left GUIDED for its
battery (ArduCopter's battery failsafe: RTL or LAND on BATT_FS_LOW_ACT or
BATT_FS_CRT_ACT) leaves the swarm the same way, as the paper's case V has a
vehicle leave, and the reason names the battery (:func:`battery_failsafe`); it
is not in GUIDED, so it is not held but left to fly home or land on its own.
A silent vehicle is not judged
(:data:`SILENT_S`): at a sped-up SITL's clock the window is shorter in wall
time than the loss timeout, and a vehicle that died mid-flight was taken for
one that would not follow. Pure: judged from what is passed in.
"""

from __future__ import annotations

import collections
import re

import numpy as np

from gcs.energy import CHARGE_STATE_NAMES, LOW_CHARGE_STATES
from gcs.mavlink.fleet import VehicleRecord

DIVERGE_S = 5.0
"""The window over which a vehicle's path is compared with its commands, s of mission time."""
DIVERGE_VMAX_MPS = 5.0
"""Commands are judged as if clipped to this horizontal speed, which any quadrotor flies, m/s."""
DIVERGE_MIN_M = 20.0
"""Commanded horizontal travel in the window below which no judgement is made, m."""
SILENT_S = 1.0
"""A vehicle not heard for this long (ground-station time, s) is not judged: its position
is old news, not a path, and loss detection takes it out if the silence goes on."""


BATTERY_LEVEL_TEXT = re.compile(r"^Battery \d+ is (low|critical)\b", re.IGNORECASE)
"""ArduPilot's STATUSTEXT when a battery failsafe level is reached ("Battery 1 is low 10.40V
used 2312 mAh", AP_BattMonitor::check_failsafes)."""
BATTERY_FAILSAFE_TEXT = re.compile(r"^Battery Failsafe\b", re.IGNORECASE)
"""ArduCopter's STATUSTEXT as it acts on the failsafe (events.cpp, handle_battery_failsafe)."""

BATTERY_WHY = "battery failsafe"
"""How :func:`left_guided`'s reason begins when the battery took the vehicle away."""


def battery_failsafe(v: VehicleRecord) -> str | None:
    """What says the vehicle's battery failsafe fired, or None.

    Its latest "Battery N is low/critical ..." STATUSTEXT (the voltage and
    charge used), else the charge state of BATTERY_STATUS (LOW or worse), else
    a bare "Battery Failsafe" text. ArduPilot's failsafe levels never go back
    down until a reboot, so an old text still speaks for the vehicle.
    """
    texts = [t.strip() for t in v.statustexts]
    level = [t for t in texts if BATTERY_LEVEL_TEXT.match(t)]
    if level:
        return level[-1]
    if v.battery_charge_state in LOW_CHARGE_STATES:
        pct = "" if v.battery_pct is None else f", {v.battery_pct}% left"
        return f"charge state {CHARGE_STATE_NAMES[v.battery_charge_state]}{pct}"
    if any(BATTERY_FAILSAFE_TEXT.match(t) for t in texts):
        return "Battery Failsafe"
    return None


def left_guided(v: VehicleRecord) -> str | None:
    """Why a flying vehicle no longer takes the swarm's commands (out of its control mode:
    GUIDED, OFFBOARD), or None.

    A vehicle whose battery failsafe fired and that flies one of its modes
    (the strategy's ``failsafe_modes``) is named for it: "battery failsafe
    (Battery 1 is low 10.40V used 2312 mAh): RTL". Any other mode change (a
    pilot, another failsafe, PX4's offboard loss) is "left GUIDED (mode
    LOITER)" or "left OFFBOARD (mode AUTO.LOITER)", with the battery's word
    after it if it is low (BATT_FS_LOW_ACT 0 only warns: a pilot may take it
    home).
    """
    flavour = v.flavour
    if v.mode is None or flavour.in_control(v):
        return None
    mode = flavour.mode_name(v.mode)
    battery = battery_failsafe(v)
    if battery is not None and v.mode in flavour.failsafe_modes:
        return f"{BATTERY_WHY} ({battery}): {mode}"
    low = "" if battery is None else f"; battery low ({battery})"
    return f"left {flavour.control_mode_name} (mode {mode}){low}"


def departure_event(v: VehicleRecord, why: str) -> str:
    """The operator's event for a vehicle taken out of the swarm for ``why``.

    One that went for its battery is not held (it is not in its control mode,
    and is never commanded back): "vehicle 3 left the swarm (battery failsafe
    (...): RTL): not held, it flies RTL on its own". One that another failsafe
    sent home (PX4's offboard loss without RC ends in Return) is not held
    either: "vehicle 3 diverged (left OFFBOARD (mode AUTO.RTL)): not held, it
    flies AUTO.RTL on its own". Any other: "vehicle 3 diverged (...): held"
    (by us, or by the BRAKE or Hold it is in).
    """
    flavour = v.flavour
    mode = flavour.mode_name(v.mode)
    on_its_own = f"not held, it flies {mode} on its own"
    if why.startswith(BATTERY_WHY) and not flavour.in_control(v):
        return f"vehicle {v.agent_id} left the swarm ({why}): {on_its_own}"
    if not flavour.in_control(v) and v.mode in flavour.own_way_home:
        return f"vehicle {v.agent_id} diverged ({why}): {on_its_own}"
    return f"vehicle {v.agent_id} diverged ({why}): held"


def off_track(
    track: collections.deque, t: float, pos_enu_m: np.ndarray, vel_cmd_enu_mps: np.ndarray
) -> str | None:
    """Add this tick to ``track`` (the vehicle's window) and judge it; why it diverged, or None."""
    track.append((t, pos_enu_m, vel_cmd_enu_mps.copy()))
    while track and t - track[0][0] > DIVERGE_S:
        track.popleft()
    if len(track) < 3 or t - track[0][0] < 0.9 * DIVERGE_S:
        return None
    times = np.array([x[0] for x in track])
    cmds = np.array([x[2] for x in track])
    cmds[:, 2] = 0.0  # the horizontal way only (see above)
    # Judge against what a quadrotor can fly: a law asking for 170 m/s (the paper's
    # unclipped scenarios, large swarms) is not obeyed by anyone, and that is not
    # divergence.
    speed = np.linalg.norm(cmds, axis=1, keepdims=True)
    cmds = cmds * np.minimum(1.0, DIVERGE_VMAX_MPS / np.maximum(speed, 1e-9))
    asked = (cmds[:-1] * np.diff(times)[:, None]).sum(axis=0)
    asked_m = float(np.linalg.norm(asked))
    if asked_m < DIVERGE_MIN_M:
        return None
    moved = pos_enu_m - track[0][1]
    along = float(np.dot(moved[:2], asked[:2])) / asked_m
    if along < 0.25 * asked_m:
        return (
            f"moved {along:.1f} m of the {asked_m:.1f} m commanded horizontally in {DIVERGE_S:g} s"
        )
    return None
