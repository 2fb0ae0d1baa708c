"""The state-dependent method (``cdsp-sd``): a metric ``M(z) = sum_j w_j(z) M_j``, certified on a region.

The constant-metric fit (``cdsp``) gives candidates (mixture, A_k, M), each certified
globally by K LMIs. This method keeps the best candidate's mixture (plus one broad background
component at the goal), frees A_k and the matrices M_j, and enforces the condition of
docs/design.md#the-state-dependent-metric, ``J^T M + M J + Mdot + gamma M <= -margin I``, at training states: an
even subsample of the demonstrations, a Sobol sample of the region box, and pool states that
violated an earlier step.

The condition is bilinear in (A_k, M_j): linear in the M_j for a fixed field and affine in
the A_k for fixed M_j (convex_step.py). Each convex step minimises the reproduction-aware
least-squares objective (training.py) subject to the condition linearised at the current
pair (a QP with small LMIs, Clarabel, ~0.1 s on LASA), then checks the exact condition on the
sample and a 16384-state Sobol pool with a backtracking line search, and the dense grid; a
refused step shrinks the trust region (convex_scheme.py). Every candidate, the constant-metric
ones included, is verified on the dense grid (candidate.py), and fit.py selects one.

Why the background component: without it the widest demonstration components dominate h far
from the demonstrations, their A_k must then be contracting on their own there, and on Sharpc
even 5 % of the step towards the least-squares field violated the condition on 92 % of the
box (3 % with the background, all within ~0.1 of the demonstrations). Measured on LASA
(``cdsp bench lasa --methods cdsp,cdsp-sd,seds``, before the region changes below): mean SEA
211.4 against cdsp's 219.1, a state-dependent model selected on 12 of 30 motions (Sharpc
225 -> 158, JShape_2 451 -> 385, PShape 360 -> 311), never worse than cdsp (the selection
keeps the constant-metric candidates), 6000 of 6000 region starts converged, median fit
3.5 s. What did not work, and was removed: the homotopy ``(1 - lambda) A_base + lambda A_ls``
with a metric SDP per lambda (the base's LMIs are active, so the SDP's best slack fell like
-3 lambda: no lambda > 0 was certified on Sharpc); alternating metric SDP / constrained field
(it stalls at the first field step, whose constraints the re-centred metric cannot relax);
and IPOPT on the condition's principal minors at sample states, aggregated per group
(its solutions within the time budget violated the dense check on 29 of 30 LASA motions).

The weights w_j are the responsibilities of a *metric mixture*: the field's priors and means
with covariances ``Sigma_j + s^2 I`` (``metric_bandwidth`` s). The field's own responsibilities
switch sharply between narrow components, and Mdot grows with the weights' gradients; with the
field's h_k as weights the solutions violated the condition by orders of magnitude between the
sample points.

A finite sample certifies only approximately, hence two checks after each step:

1. verification of the exact condition on a regular grid of cell centres over the box
   (``check_per_axis``^d states), which no step saw: a candidate whose largest eigenvalue
   there is not negative is refused;
2. the certified region: ``{x in box : V(x) <= level}`` with ``V(z) = z^T M(z) z`` and level
   the least V over the sampled face points where the field does not point strictly inwards
   (:func:`cdsp.certificates.contraction.face_exit_points`), shrunk by
   :data:`~cdsp.learn.state_dependent.candidate.LEVEL_SAFETY` (docs/design.md#the-state-dependent-metric: if V
   falls inside the box and the field enters the box wherever the sublevel meets a face, that
   sublevel set is forward invariant).

What is guaranteed: the condition holds at every check point with the reported margin, and
(by the sublevel argument) trajectories that start in the certified region stay in it and
converge, *if* the condition holds between check points too. That last step is not proved:
``lipschitz_margin`` estimates the worst value between grid points (margin + the largest
finite-difference slope x half a cell per axis); it is reported, not enforced, and is often
positive.

The default box is the demonstrations' bounding box enlarged by twice its size per side
(``region_margin`` 2): with 25 % the goal sat close to a face and the sublevel held 23 of the
210 LASA demonstration starts. The price: the state-dependent candidates must satisfy the
condition on a larger box.

**Every demonstration start is certified** (fit.py). A constant-metric candidate (all M_j = M)
is certified by its LMIs on all of R^d (Mdot = 0, the condition is a convex combination of the
LMI matrices), so its region is *global* (``CertifiedRegion.scope``; no grid, re-verified on
load from the LMIs): before, it reported a box sublevel, and on LASA Spoon that sublevel held
0 of its 7 starts (7 of 210 starts outside over the 30 motions). A state-dependent candidate
is selected only if its certified region (box and sublevel) holds every demonstration start;
if no candidate that passes its check does, the fit raises CertificateError naming the starts.
The region, its scope and the starts inside are in ``info`` (``certified_region``,
``certified_scope``, ``starts_in_region`` / ``n_starts``, ``selection``), the fit log and
``cdsp info``.

**Outside LASA** (benchmarks/sd_outside_lasa.py, results in benchmarks/results/sd_outside_lasa:
the three robottasks recordings in 3-D and projected on two axes, four synthetic motions).
Why the state-dependent candidates fell back, measured on the recordings: (1) on the default
box (5x the demonstrations' extent per axis, 125x their volume in 3-D) the convex steps barely
move: the condition over the whole box binds, the training SEA changed by < 1e-3 scaled (pouring
3-D 0.0339 -> 0.0341), and on openbox 3-D no step passed the 36^3 grid although each passed the
16384-state pool; (2) the objective (velocity least squares with corrective samples) does not
follow SEA: on bottle2shelf x-z the first step from the joint candidate raised the training SEA
from 0.0733 to 0.0896; (3) raising ``max_solves`` 10 -> 30 changed nothing on those four sets
(pouring 3-D, openbox 3-D, pouring x-y, bottle2shelf x-z) and tripled the fit time. On a box of
half the extent per side (``region_margin`` 0.5) the steps do lower the training SEA (pouring
3-D 0.0339 -> 0.0321, openbox 3-D 0.0239 -> 0.0229) but the sublevel (capped by the faces
where the field leaves the box) held 1 of 9 pouring starts. Hence the second pass
(``tight_region_margin`` 0.5, half the solves) on that box when the first engages nowhere,
refused wherever its region misses a start. The tight margin 0.5 was cross-validated against 0
(no second pass) and 1 by leave-one-out on LASA's holdout training demonstrations
(benchmarks/results/sd_selection: mean 227.2 against 227.3 and 227.6 mm²); selection between
the passes is by training SEA, as for K. Measured with it (``--jobs 1``): LASA protocol
all mean SEA 210.8 (211.4 before), state-dependent on 14 of 30 motions (Multi_Models_1 14.8 ->
14.6 and heee 384.7 -> 365.7 from the tight box), 210 of 210 starts certified, median fit 2.7 s,
max 4.8 s; outside LASA state-dependent on 5 of 10 sets (openbox 3-D 66.7 -> 64.0 cm²,
bottle2shelf 3-D 97.7 -> 97.2, two x-y projections by < 1 %, the synthetic swing 0.1002 ->
0.0991 m²), 78 of 78 starts certified, median fit 5.1 s, max 12.4 s (3-D; 7.0 s and 18.7 s in a
re-run at a slower hour with every result the same, plain cdsp's median 1.41 s against 0.88 s). Where it falls back,
every certified step that holds the starts reproduces worse than the constant metric on the
training data (or, helix 3-D, none holds them): the selection engages wherever a certified
step lowers the training error, but the steps rarely lower it by much.
"""
