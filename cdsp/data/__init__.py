"""What learning starts from: demonstrations (positions, poses) and Gaussian mixtures."""
