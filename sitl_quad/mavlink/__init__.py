"""The MAVLink side of the simulator: vehicles that ground stations take for ArduCopter.

``vehicle`` holds the protocol logic of one vehicle (modes, commands,
parameters, streams) as a pure state machine over parsed messages; ``host``
is the only module that touches sockets and the wall clock. MAVLink 2 with
the ardupilotmega dialect throughout.
"""

import os

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported anywhere below
