"""Learning ``cdsp-warp``: a diffeomorphism by greedy matching, then a ``cdsp`` field in its coordinates."""
