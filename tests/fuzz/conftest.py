"""Hypothesis profiles of the fuzz suite: ``fuzz`` (200 examples per parser, the default
run) and ``fuzz-slow`` (10,000, ``pytest -m slow tests/fuzz``)."""

from hypothesis import HealthCheck, settings

_COMMON = dict(deadline=None, print_blob=True,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                      HealthCheck.filter_too_much])
# the default run is reproducible (the same examples every run, no example database); the
# slow run explores afresh and keeps what fails in .hypothesis/
settings.register_profile("fuzz", max_examples=200, derandomize=True, database=None, **_COMMON)
settings.register_profile("fuzz-slow", max_examples=10_000, **_COMMON)
