"""Perception: odometry, the Kalman wall estimate and the beacon tracker, from SensorFrames."""
