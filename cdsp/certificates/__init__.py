"""Contraction certificates: the mathematics, the checks, and the region a certificate covers."""
