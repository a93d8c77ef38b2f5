"""Gimbal manager v2 client, camera (zoom) client, and the pan/tilt <-> gimbal quaternion mapping."""
