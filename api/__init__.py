"""The REST API: thin FastAPI routes over :class:`gcs.service.SwarmService`."""
