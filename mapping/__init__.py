"""The tunnel map: model, lineage CSV formats, validation, route planner, geometry and rendering.

This package knows nothing of the robot; everything else builds on it.
"""
