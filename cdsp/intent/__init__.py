"""Human intention inference: where is the partner reaching? (seed chapters 2 and 3)."""
