"""Prescribed motions of obstacles, for scene scripts: ``from warp_pcisph.motion import Oscillation``.

The implementation lives in :mod:`warp_pcisph.geometry.motion`; this module re-exports its public names.
"""

from .geometry.motion import Oscillation, Rocking, Sweep, UsdMotion, pose, quat_matrix, transform

__all__ = ["Oscillation", "Rocking", "Sweep", "UsdMotion", "pose", "quat_matrix", "transform"]
