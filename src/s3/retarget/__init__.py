"""Retargeters: a human MotionClip to a G1 RobotReference (``make_retargeter`` in ``registry``)."""
