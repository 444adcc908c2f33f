"""Rig model: physical spec, virtual-camera geometry, depth models and the calibrated rig."""
