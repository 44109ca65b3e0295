"""The simulation: the plan (Scenario to the core's structures), the one driver over the compiled
core, the trajectory and the run's status."""
