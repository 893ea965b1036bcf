"""gcs: the ground-station side: telemetry recording and review, later the live swarm service.

gcs never imports sitl_quad: the ground station must fly real vehicles with no
simulator installed.
"""
