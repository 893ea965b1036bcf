"""The PARAM_* protocol over the vehicle's :class:`~sitl_quad.mavlink.params.ParamTable`.

Also the MAVFTP refusal that makes ground stations fall back to
PARAM_REQUEST_LIST at once.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl_quad.mavlink.params import GAIN_PARAMS, ParamError
from sitl_quad.mavlink.vehicle_state import VehicleCore, VehicleView


class Parameters(VehicleCore):
    """PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET, and FTP's NAK."""

    def _on_param_request_list(self, msg, now_s: float, view: VehicleView) -> list:
        return [self._param_value(name) for name in self.params.names()]

    def _on_param_request_read(self, msg, now_s: float, view: VehicleView) -> list:
        name = _param_name(msg.param_id)
        if msg.param_index >= 0:
            names = self.params.names()
            if msg.param_index >= len(names):
                return []
            name = names[msg.param_index]
        return [self._param_value(name)] if name in self.params.names() else []

    def _on_param_set(self, msg, now_s: float, view: VehicleView) -> list:
        name = _param_name(msg.param_id)
        try:
            self.params.set(name, self.params.from_wire(name, float(msg.param_value)))
        except ParamError as e:
            return [self._text(mav.MAV_SEVERITY_WARNING, str(e))]
        if name in GAIN_PARAMS:
            self.gains_changed = True
        # SYSID_THISMAV is stored and, as on ArduPilot, takes effect on the next start.
        return [self._param_value(name)]

    def _param_value(self, name: str):
        return mav.MAVLink_param_value_message(
            name.encode(),
            self.params.wire_value(name),
            self.params.type_of(name),
            len(self.params),
            self.params.index(name),
        )

    def _on_ftp(self, msg, now_s: float, view: VehicleView) -> list:
        """MAVFTP is not implemented: NAK every request with 'file not found'.

        Ground stations (MAVProxy, QGC) first try to fetch parameters as a file
        over FTP and fall back to PARAM_REQUEST_LIST at once on this NAK, instead
        of after several seconds of time-outs. AUTOPILOT_VERSION does not
        advertise FTP.
        """
        req = bytes(msg.payload)
        seq = int.from_bytes(req[0:2], "little")
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        reply[2] = req[2]  # session
        reply[3] = 129  # NAK
        reply[4] = 1  # one byte of data: the error
        reply[5] = req[3]  # the opcode being answered
        reply[12] = 10  # FileNotFound
        return [
            mav.MAVLink_file_transfer_protocol_message(
                0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)
            )
        ]


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return raw.rstrip("\0")
