"""Fitting ``gmr``: plain Gaussian mixture regression, no guarantee.

The baseline that shows what the contraction constraints cost and buy: EM on [z; zdot] for
each candidate K, the regression matrices of the joint mixture as the field. Of the K whose
field fits the training velocities better than the linear field ``-c z``, the one whose
reproductions sweep the least error area is returned.
"""

from __future__ import annotations

import numpy as np

from cdsp.learn.em import fit_joint_mixture
from cdsp.learn.options import FitOptions
from cdsp.learn.record import FitRecord
from cdsp.learn.scoring import (
    MixtureField,
    reproduction_sea,
    velocity_mse,
    worse_than_baseline,
)
from cdsp.learn.training_data import TrainingData, even_subsample
from cdsp.primitives.position import PositionPrimitive


def fit_gmr(data: TrainingData, options: FitOptions, record: FitRecord) -> PositionPrimitive:
    """An uncertified position primitive by Gaussian mixture regression.

    Raises:
        FitError: every K's field fits the velocities worse than the linear baseline.
    """
    em_index = even_subsample(len(data.z), options.em.samples)
    best, least_mse = None, np.inf
    for kc in options.em.n_components:
        joint = fit_joint_mixture(data.z[em_index], data.v[em_index], kc, seed=options.em.seed)
        mixture = joint.position_marginal()
        a_em, b_em = joint.regression()
        field = MixtureField(mixture, a_em, b_em)
        sea, mse = reproduction_sea(field, data.paths, data.dts), velocity_mse(field, data.z, data.v)
        record.log(f"K={mixture.n_components}: GMR, velocity error {mse:.4g} (baseline {data.baseline:.4g}), "
                   f"reproduction SEA {sea:.4g}")  # fmt: skip
        least_mse = min(least_mse, mse)
        if mse <= data.baseline and (best is None or sea < best[0]):
            best = (sea, mse, field)
    if best is None:
        raise worse_than_baseline("gmr", least_mse, data.baseline)
    sea, mse, field = best
    record.info.update(solver_status="none (unconstrained GMR)", n_components=field.mixture.n_components,
                       fit_s=record.elapsed(), reproduction_sea_scaled=sea, velocity_mse_scaled=mse)  # fmt: skip
    return PositionPrimitive(mixture=field.mixture, a=field.a, b=field.b, method="gmr", info=record.info, **data.scales)
