"""Behaviour trees (py_trees) that drive the robot; the blackboard keys live in ``trees.keys``."""
