"""Kinematics: the motion cycle (`simulate`, `Motion`) and its checks."""
