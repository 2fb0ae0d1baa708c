"""The constant-metric methods (``cdsp``, ``seds``): IPOPT under K LMIs in one metric M.

problem.py builds the CasADi problems, ipopt.py solves one, solve.py solves a candidate's
problems (the regression problem with its restart, the joint refinement), candidates.py
produces and scores the candidates, fit.py selects one and checks its certificate.
"""
