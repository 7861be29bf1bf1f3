"""Driving the servos: command formats (CSV, ROS 2 JointTrajectory JSON) and the serial link.

The serial line protocol is documented in :mod:`cauto_opt.drive.protocol`.
"""
