"""The built-in virtual work cell: camera, bench, robot, workers and screwgun, with ground truth."""

from agent.sim.cell import VirtualCell
from agent.sim.workers import WorkerProfile, make_worker, make_workers

__all__ = ["VirtualCell", "WorkerProfile", "make_worker", "make_workers"]
