"""Closed-form kinematics of the I-TECH arm: Eq. 1-25 of the paper, with its sign errors corrected."""

from itech_arm.kinematics.inverse import UnreachableError, ik_all, ik_all_batch, wtopi

__all__ = ["UnreachableError", "ik_all", "ik_all_batch", "wtopi"]
