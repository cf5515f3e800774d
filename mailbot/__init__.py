"""mailbot: the robot's runtime (perception, simulator, drivers, runner, service)."""

__version__ = "0.1.0"
