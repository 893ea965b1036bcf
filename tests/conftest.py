"""Shared hypothesis settings: deterministic and bounded, so CI time stays predictable."""

from hypothesis import HealthCheck, settings

settings.register_profile(
    "repo",
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,  # no replay of earlier failures: every run sees the same examples
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("repo")
