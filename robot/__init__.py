"""Robot adapters: drivers, the simulated robot, the mission daemon and its run log."""
