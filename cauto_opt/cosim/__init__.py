"""Co-simulation: the board (the Python emulator, or the firmware under simavr) with the MuJoCo twin as
its plant, in lockstep on simulated time (:mod:`cauto_opt.cosim.plant`, :mod:`cauto_opt.cosim.session`)."""

from cauto_opt.cosim.plant import TwinPlant
from cauto_opt.cosim.session import CoSimulation, start_cosimulation

__all__ = ["CoSimulation", "TwinPlant", "start_cosimulation"]
