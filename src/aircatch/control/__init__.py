"""Physics-free control laws shared by the simulated world (the target drone's own controller)
and the simulated autopilot of our UAVs."""
