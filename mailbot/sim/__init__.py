"""The simulator: a world built from a map's geometry and a Create 2 whose sensors behave like
the lineage's measured hardware, stepped by the same clock the runner uses on the robot."""
