"""What a mission needs of the ground station and of the mesh: the seam for fakes.

:class:`~gcs.mavlink.station.GroundStation` and :class:`~gcs.mesh.Mesh`
provide these; :mod:`gcs.fakes` provides them without sockets, SITL or Zenoh,
so mission logic (states, preparation, arrival, separation, abort) is tested
in milliseconds, and the end-to-end tests over UDP remain the proof.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from gcs.mavlink.fleet import VehicleRecord
from gcs.mesh import AgentState


class PendingLike(Protocol):
    """A command in flight: ``poll()`` is False while waiting, True once accepted, and raises
    :class:`~gcs.errors.CommandError` for a refusal or silence."""

    @property
    def attempts(self) -> int: ...

    def poll(self) -> bool: ...


class StationPort(Protocol):
    """The ground station as a mission uses it."""

    rx_perf_s: float
    """perf_counter() when the link being folded was found readable (control-loop latency)."""
    on_message: list[Any]
    """Called as ``callback(link, vehicle or None, msg)`` for every message received."""
    after_link: list[Callable[[], None]]

    @property
    def vehicles(self) -> list[VehicleRecord]: ...

    def now_s(self) -> float: ...

    def pump(self, timeout_s: float = 0.1) -> None: ...

    def send_velocity(self, vehicle: VehicleRecord, vel_enu_mps) -> None: ...

    def lower_streams(self, factor: float = 0.5) -> dict[int, float]: ...

    def set_mode(self, vehicle: VehicleRecord, custom_mode: int, **kw) -> PendingLike: ...

    def arm(self, vehicle: VehicleRecord, **kw) -> PendingLike: ...

    def takeoff(self, vehicle: VehicleRecord, alt_m: float, **kw) -> PendingLike: ...

    def land(self, vehicle: VehicleRecord, **kw) -> PendingLike: ...

    def return_to_launch(self, vehicle: VehicleRecord, **kw) -> PendingLike: ...

    def hold(self, vehicle: VehicleRecord, **kw) -> PendingLike | None: ...


class EndpointPort(Protocol):
    """One agent's place on the mesh."""

    def __call__(self, state: AgentState) -> None: ...

    def join(self) -> None: ...

    def leave(self) -> None: ...

    def close(self) -> None: ...


class MeshPort(Protocol):
    """The mesh as a mission uses it."""

    def agent(self, sysid: int) -> EndpointPort: ...

    def on_states(self, callback: Callable[[AgentState], None], *, pulled: bool = False) -> Any: ...

    def pull_states(self) -> int: ...

    def publish_states(self, states: list[AgentState]) -> None: ...

    def on_liveliness(self, callback: Callable[[int, bool], None]) -> Any: ...

    def on_mission(self, callback: Callable[[dict], None]) -> Any: ...

    def publish_mission(self, mission: dict) -> None: ...

    def release(self, declared: Any) -> None: ...
