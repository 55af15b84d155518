"""The MuJoCo puppet: a model built from a rig, the `sim` backend, and the virtual servo bus.

`import sim` is light: mujoco is imported by the functions that need it.
"""

from sim.model import build_model, build_spec, to_mjcf
from sim.virtual_bus import VirtualBus

__all__ = ["VirtualBus", "build_model", "build_spec", "to_mjcf"]
