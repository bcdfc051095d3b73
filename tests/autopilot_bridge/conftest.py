"""The SITL tests' fixtures (sitl_fixtures.py: a unique module name, tests/link uses them too)."""
from sitl_fixtures import empty_scene, vehicle_factory  # noqa: F401
