"""Pure robotics, numpy only: the scene model, occupancy grid, A*, path shortening, the paper's PID controller, goals and robot state."""
