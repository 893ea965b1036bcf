"""The ground station's MAVLink side: packets, links, the fleet registry and commands.

MAVLink 2 with the ardupilotmega dialect throughout. ``packets`` are pure
builders, ``links`` own the sockets, ``fleet`` keeps what each vehicle said,
``station`` ties them into one event loop with request-reply commands.
"""

import os

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported below
