"""The PyBullet world (the only pybullet import) and the conventional navigation workflow on it."""
