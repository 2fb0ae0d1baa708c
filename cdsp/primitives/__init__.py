"""Learned movement primitives: position, state-dependent metric, orientation and pose."""
