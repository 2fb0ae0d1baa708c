"""State spaces a primitive moves in, each with a chart to the tangent space at the goal."""
