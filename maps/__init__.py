"""Bundled tunnel maps, one directory each (``junctions.csv``, ``beacons.csv``, ``hallways.csv``)."""
