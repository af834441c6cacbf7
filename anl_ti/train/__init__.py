"""Training: the shared-memory A3C trainer, imitation of the exact planner, training and validation mazes."""
