"""The MuJoCo plant of the paper's experiment (Smits et al., iTASC, Sec. VII): the
contour-following cell built from the task's own robot files."""

from itascc.sim.paper.loop import Simulation, simulate, summarize

__all__ = ["Simulation", "simulate", "summarize"]
