"""The SITL host: many simulated vehicles in one process, each on its own UDP port.

The only part of sitl_quad that does I/O. One :class:`~sitl_quad.sim.Fleet`
steps every vehicle's physics as one array at 400 Hz; the protocol and mode
logic of each vehicle (:class:`~sitl_quad.mavlink.vehicle.SimVehicle`) runs
at ``logic_rate_hz`` (default 20 Hz: far faster than GUID_TIMEOUT or any mode
transition needs) and whenever a message arrives. All sockets are served by
one selector (epoll), with no busy polling: the loop sleeps until a datagram
arrives or the next simulated tick is due on the wall clock.

Time: simulated time runs ``speedup`` times faster than the wall clock, one
clock for all vehicles; time_boot_ms, GPS time and TIMESYNC report simulated
time. If the host cannot keep up, simulated time falls behind rather than
skipping physics steps, and :attr:`SitlHost.real_time_factor` says so.

Each vehicle's socket, and what it accepts (with a signing key, only signed
packets; otherwise every sysid, as ArduCopter), is its
:class:`~sitl_quad.mavlink.endpoint.Endpoint`: a vehicle answers whoever
talked to it (the last few clients) and, with ``out``, also streams there.
``gcs_sysids`` are SYSID_MYGCS and any further ground-station sysids: whose
HEARTBEAT keeps the GCS failsafe quiet, as on ArduCopter.

Disturbances, off by default: ``wind`` (steady wind and gusts in the physics,
:class:`~sitl_quad.params.Wind`) and ``gps`` (each vehicle's position error,
:class:`~sitl_quad.gps.GpsNoise`, advanced once per logic tick). With GPS
noise, the vehicle logic, every reported position and the position-hold loop
all see the noisy position, as an autopilot flying on its EKF does; the
velocities stay true (GPS Doppler velocity is good to about 0.1 m/s), and the
land detector senses real ground contact (ArduCopter's uses thrust and
acceleration, not the GPS).

Batteries (:mod:`sitl_quad.battery`): every vehicle has a LiPo pack, 3S 3300
mAh and full by default (``battery``, ``battery_mah``, ``battery_start_pct``:
one value for all or one per vehicle), drained once per logic tick by the
thrust its rotors gave at the end of the tick; its vehicle reports it and
runs ArduCopter's battery failsafe on it
(:mod:`~sitl_quad.mavlink.battery_monitor`).
"""

from __future__ import annotations

import logging
import math
import selectors
import time
from dataclasses import dataclass, field

import numpy as np

from sitl_quad import _kernels as k
from sitl_quad.battery import Batteries, BatteryPack, BatteryReading, packs_for
from sitl_quad.errors import SitlError
from sitl_quad.gps import GpsNoise, GpsNoiseParams
from sitl_quad.mavlink.endpoint import Endpoint
from sitl_quad.mavlink.params import GAIN_PARAMS, ParamError
from sitl_quad.mavlink.px4_vehicle import Px4Vehicle
from sitl_quad.mavlink.vehicle import SimVehicle, VehicleView
from sitl_quad.params import Airframe, ModelOptions, StabilizerGains, Wind
from sitl_quad.sim import Fleet
from sitl_quad.state import EULER, POS, RATES
from swarm_mavlink.geo import Home, enu_to_geodetic

log = logging.getLogger("sitl")


def sysid_of(sysid_start: int, index: int) -> int:
    """The sysid of vehicle ``index``: one MAVLink network holds 254, so past that they repeat.

    Every vehicle has its own UDP link, and a ground station tells vehicles
    apart by (link, sysid), so a thousand vehicles in one host is fine.
    """
    return 1 + (sysid_start - 1 + index) % 254


@dataclass
class HostCounters:
    """Traffic of the whole host."""

    datagrams: int = 0
    messages: int = 0
    bad: int = 0
    """Datagrams or frames that did not parse (garbage, truncated, bad CRC, unknown id)."""
    ticks: int = 0
    per_vehicle_bad: dict = field(default_factory=dict)
    rejected_signing: int = 0
    """Frames refused by signing: unsigned, wrongly signed, replayed."""


AUTOPILOTS: dict[str, type[SimVehicle]] = {"ardupilot": SimVehicle, "px4": Px4Vehicle}
"""The personalities a host's vehicles can have (``swarm sitl --autopilot``)."""


class SitlHost:
    """N simulated ArduCopter (or PX4) vehicles: :meth:`open`, then :meth:`run` or
    :meth:`serve_once`."""

    def __init__(
        self,
        spawn_enu_m,
        *,
        sysid_start: int = 1,
        base_port: int = 14560,
        bind: str = "127.0.0.1",
        home: Home | None = None,
        speedup: float = 1.0,
        out: tuple[str, int] | None = None,
        settle_s: float = 3.0,
        logic_rate_hz: float = 20.0,
        physics_rate_hz: float = 400.0,
        airframe: Airframe | None = None,
        gains: StabilizerGains | None = None,
        signing_key: bytes | None = None,
        gcs_sysids: tuple[int, ...] | None = (255,),
        params: dict[str, float] | None = None,
        wind: Wind | None = None,
        gps: GpsNoiseParams | None = None,
        seed: int = 0,
        battery: BatteryPack | None = None,
        battery_mah=None,
        battery_start_pct=None,
        autopilot: str = "ardupilot",
    ) -> None:
        spawn = np.atleast_2d(np.asarray(spawn_enu_m, dtype=float))
        n = spawn.shape[0]
        if autopilot not in AUTOPILOTS:
            raise SitlError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
        self.autopilot = autopilot
        """Whose personality the vehicles have: ``ardupilot`` (ArduCopter) or ``px4``."""
        vehicle_class = AUTOPILOTS[autopilot]
        if not 1 <= sysid_start <= 254:
            raise SitlError(f"sysid_start must be in 1..254, got {sysid_start}")
        if not speedup > 0:
            raise SitlError(f"speedup must be > 0, got {speedup}")
        if not 1 <= base_port <= 65535 - n:
            raise SitlError(f"ports {base_port}..{base_port + n - 1} are not valid UDP ports")
        self.n = n
        self.home = home or Home()
        self.speedup = float(speedup)
        self.base_port = int(base_port)
        self.bind = bind
        self.out = out
        self.gains = gains or StabilizerGains()
        self.airframe = airframe or Airframe()
        self.fleet = Fleet(
            spawn,
            airframe=self.airframe,
            options=ModelOptions(ground=True, wind=wind),
            gains=self.gains,
            rate_hz=physics_rate_hz,
        )
        self.fleet.command_off()
        self.gps = GpsNoise(n, gps, seed) if gps is not None and gps.enabled else None
        """Each vehicle's GPS error (None: exact positions)."""
        self._nav_m = np.zeros((n, 3)) if self.gps is None else self.gps.offsets_enu_m
        if self.gps is not None:
            self.fleet.nav_error_enu_m = self._nav_m
        packs = packs_for(n, battery or BatteryPack(), battery_mah, battery_start_pct)
        self.batteries = Batteries(packs)
        """Every vehicle's pack (stepped with the logic ticks)."""
        self.vehicles = [
            vehicle_class(
                sysid_of(sysid_start, i),
                spawn[i],
                self.home,
                gains=self.gains,
                settle_s=settle_s,
                mass_kg=self.airframe.mass_kg,
                gps=None if self.gps is None else self.gps.params,
                batt_capacity_mah=packs[i].capacity_mah,
                batt_cells=packs[i].cells,
            )
            for i in range(n)
        ]
        gcs = tuple(gcs_sysids or (255,))
        for v in self.vehicles:
            v.set_gcs_sysids(gcs)
        for name, value in (params or {}).items():
            # Start-up values, as ArduPilot SITL's defaults file: checked like a PARAM_SET.
            for v in self.vehicles:
                try:
                    v.params.set(name, float(value))
                except ParamError as e:
                    raise SitlError(f"parameter {name}={value}: {e}") from None
                v.gains_changed = v.gains_changed or name in GAIN_PARAMS
        for v, pack in zip(self.vehicles, packs, strict=True):
            v.reset_battery_monitor(pack.start_pct)  # with BATT_CAPACITY as now set
        self.steps_per_tick = max(1, round(physics_rate_hz / logic_rate_hz))
        self.tick_s = self.steps_per_tick * self.fleet.dt_s
        self.counters = HostCounters()
        self.signing_key = signing_key
        """With a key: every packet is signed, and unsigned or wrongly signed ones are refused."""
        self.gcs_sysids = frozenset(gcs)
        """SYSID_MYGCS and the other ground stations whose HEARTBEAT feeds the GCS failsafe."""
        self._selector: selectors.BaseSelector | None = None
        self._endpoints: list[Endpoint] = []
        self._wall0 = 0.0
        self._closed = False

    # ------------------------------------------------------------- lifecycle

    def open(self) -> None:
        """Bind every vehicle's socket (vehicle i on base_port + i)."""
        self._selector = selectors.DefaultSelector()
        for i, v in enumerate(self.vehicles):
            port = self.base_port + i
            try:
                ep = Endpoint.bind(
                    (self.bind, port), v.sysid, out=self.out, signing_key=self.signing_key
                )
            except OSError as e:
                self.close()
                raise SitlError(f"cannot bind {self.bind}:{port}: {e.strerror or e}") from e
            self._endpoints.append(ep)
            self._selector.register(ep.sock, selectors.EVENT_READ, i)
        self._wall0 = time.monotonic()
        log.info(
            "%d vehicles (sysid %d..%d) on udp %s:%d..%d, speedup %g",
            self.n,
            self.vehicles[0].sysid,
            self.vehicles[-1].sysid,
            self.bind,
            self.base_port,
            self.base_port + self.n - 1,
            self.speedup,
        )

    def close(self) -> None:
        """Close every socket; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        if self._selector is not None:
            self._selector.close()
        for ep in self._endpoints:
            ep.close()

    def __enter__(self) -> SitlHost:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def packets_sent(self) -> int:
        """Datagrams sent by every vehicle so far (benchmarks read it)."""
        return sum(ep.sender.sent for ep in self._endpoints)

    # ------------------------------------------------------------- time

    @property
    def sim_time_s(self) -> float:
        """Simulated time since the host started, s."""
        return self.fleet.t_s

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall second so far (the speedup when keeping up)."""
        wall = time.monotonic() - self._wall0
        return self.sim_time_s / wall if wall > 0 else 0.0

    # ------------------------------------------------------------- loop

    def run(self, should_stop=lambda: False, *, max_wall_s: float = math.inf) -> None:
        """Serve until ``should_stop()`` is true or ``max_wall_s`` passes."""
        deadline = time.monotonic() + max_wall_s
        while not should_stop() and time.monotonic() < deadline:
            self.serve_once(max_wait_s=min(0.2, max(0.0, deadline - time.monotonic())))

    def serve_once(self, max_wait_s: float = 0.2) -> None:
        """Catch simulated time up with the wall clock, then wait for traffic or the next tick.

        What arrived while the host was behind is handled first, before time jumps
        ahead: a HEARTBEAT that waited in the socket through a stall must not look
        seconds old to the GCS failsafe (at --speedup 3 a 1 s stall is 3 s of flight).
        """
        selector = self._selector
        if selector is None:
            raise SitlError("serve_once before open()")
        for key, _ in selector.select(0):
            self._drain(key.data)
        target = (time.monotonic() - self._wall0) * self.speedup
        for _ in range(64):  # bounded catch-up; the rest on the next call
            if self.sim_time_s + self.tick_s > target + 1e-9:
                break
            self._tick()
        wait_wall = (self.sim_time_s + self.tick_s - target) / self.speedup
        timeout = min(max(wait_wall, 0.0), max_wait_s)
        for key, _ in selector.select(timeout):
            self._drain(key.data)

    def tick(self, count: int = 1) -> None:
        """Advance simulated time by ``count`` logic ticks now, whatever the wall clock says.

        Also on a host never opened: in-process tests tick it with no socket, its
        messages going nowhere (replies to :meth:`inject` are returned).
        """
        for _ in range(count):
            self._tick()

    def inject(self, i: int, msg) -> list:
        """Hand vehicle ``i`` a parsed message as if it came over its link; returns its replies.

        For in-process tests and tools: the same path as a datagram, without the socket.
        """
        v = self.vehicles[i]
        view = self._one_view(i)
        replies = v.handle(msg, self.sim_time_s, view)
        self._apply(i, v, view)
        return replies

    def _vel_one(self, i: int) -> np.ndarray:
        """World velocity of vehicle i alone (a datagram must not cost O(N))."""
        out = np.empty((1, 3))
        k.world_velocity(self.fleet.x[i : i + 1], out)
        return out

    def _agl_m(self, i: int) -> float | None:
        """True height above home, for the land detector (None: judge from the position)."""
        if self.gps is None:
            return None
        return float(self.fleet.x[i, POS.start + 2] - self.vehicles[i].spawn_enu_m[2])

    def _one_view(self, i: int) -> VehicleView:
        x = self.fleet.x[i]
        return VehicleView(
            pos_enu_m=x[POS] if self.gps is None else x[POS] + self._nav_m[i],
            agl_m=self._agl_m(i),
            vel_enu_mps=self._vel_one(i)[0],
            euler_rad=x[EULER],
            rates_flu_rps=x[RATES],
            thrust_n=float(self.fleet.forces_n[i].sum()),
            battery=self.batteries.reading(i),
        )

    def _view(
        self, i: int, vel: np.ndarray, geo=None, pos=None, batt: tuple | None = None
    ) -> VehicleView:
        x = self.fleet.x[i]
        return VehicleView(
            pos_enu_m=x[POS] if pos is None else pos[i],
            agl_m=self._agl_m(i),
            vel_enu_mps=vel[i],
            euler_rad=x[EULER],
            rates_flu_rps=x[RATES],
            thrust_n=float(self.fleet.forces_n[i].sum()),
            geodetic=None
            if geo is None
            else (float(geo[0][i]), float(geo[1][i]), float(geo[2][i])),
            battery=self.batteries.reading(i)
            if batt is None
            else BatteryReading(batt[0][i], batt[1][i], batt[2][i], batt[3][i], batt[4][i]),
        )

    def _apply(self, i: int, v: SimVehicle, view: VehicleView) -> None:
        sp = v.setpoint(view)
        f = self.fleet
        if sp.kind == "off":
            f.mode[i] = 2
        elif sp.kind == "hold":
            f.mode[i] = 1
            f.pos_sp_enu_m[i] = sp.pos_enu_m
        elif sp.kind == "descend":
            f.mode[i] = 3
            f.pos_sp_enu_m[i] = sp.pos_enu_m
            f.vel_sp_enu_mps[i] = sp.vel_enu_mps
        else:
            f.mode[i] = 0
            f.vel_sp_enu_mps[i] = sp.vel_enu_mps
        f.yaw_sp_rad[i] = sp.yaw_rad
        if v.gains_changed:
            v.gains_changed = False
            f.set_gains(v.params.gains(self.gains), rows=[i])

    def _battery_columns(self) -> tuple:
        """Every pack's reading as Python lists, so each vehicle's view costs no numpy call."""
        b = self.batteries
        return (
            b.voltage_v.tolist(),
            b.current_a.tolist(),
            b.used_mah.tolist(),
            b.used_wh.tolist(),
            b.r0_ohm.tolist(),
        )

    def _tick(self) -> None:
        self.fleet.step(self.steps_per_tick)
        armed = np.fromiter((v.armed for v in self.vehicles), dtype=bool, count=self.n)
        self.batteries.step(self.tick_s, self.fleet.forces_n, armed)
        batt = self._battery_columns()
        self.counters.ticks += 1
        now = self.sim_time_s
        vel = self.fleet.vel_enu_mps
        impacts = self.fleet.impact_mps.copy()
        self.fleet.impact_mps[:] = 0.0
        pos = None
        if self.gps is not None:  # a new GPS sample: what the vehicle believes from now on
            self._nav_m = self.gps.step(self.tick_s)
            self.fleet.nav_error_enu_m = self._nav_m
            pos = self.fleet.x[:, POS] + self._nav_m
        # Geodesy once for the whole fleet (pymap3d is iterative and costly per call).
        geo = enu_to_geodetic(self.fleet.x[:, POS] if pos is None else pos, self.home)
        for i, v in enumerate(self.vehicles):
            view = self._view(i, vel, geo, pos, batt)
            ep = self._endpoints[i] if self._endpoints else None  # None: ticked in process
            try:
                for m in v.update(now, self.tick_s, view, float(impacts[i])):
                    if ep is not None:
                        ep.send(m)
                    if m.get_type() == "STATUSTEXT":
                        log.warning("[%d] %s", v.sysid, m.text)
                self._apply(i, v, view)
                if ep is not None and ep.has_listener:
                    for m in v.streams(now, view):
                        ep.send(m)
            except Exception:  # one vehicle's fault must not stop the others
                log.exception("[%d] error in the vehicle's tick", v.sysid)

    def _drain(self, i: int) -> None:
        """Hand vehicle i what waits on its socket; count what the endpoint refused."""
        ep, v = self._endpoints[i], self.vehicles[i]
        for d in ep.receive():
            self.counters.datagrams += 1
            self.counters.rejected_signing += d.rejected_signing
            v.counters.rx_errors += d.rejected_signing
            if d.bad:
                self._count_bad(i)
            if not d.messages:
                continue
            view = self._one_view(i)
            for m in d.messages:
                self.counters.messages += 1
                try:
                    replies = v.handle(m, self.sim_time_s, view)
                except Exception:  # a message we cannot make sense of must not stop the host
                    log.exception("[%d] error handling %s", v.sysid, m.get_type())
                    self._count_bad(i)
                    continue
                for r in replies:
                    ep.send(r)
            self._apply(i, v, view)

    def _count_bad(self, i: int) -> None:
        """One more datagram or frame that did not parse, for the host and the vehicle."""
        self.counters.bad += 1
        self.vehicles[i].counters.rx_errors += 1
        sysid = self.vehicles[i].sysid
        self.counters.per_vehicle_bad[sysid] = self.counters.per_vehicle_bad.get(sysid, 0) + 1
