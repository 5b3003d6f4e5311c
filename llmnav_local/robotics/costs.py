"""Nav2's cost values of a cell (nav2_costmap_2d cost_values.hpp), shared by the cost grid and its users."""

LETHAL = 254  # an obstacle is there
INSCRIBED = 253  # the robot's disc would overlap an obstacle: not traversable
FREE = 0
