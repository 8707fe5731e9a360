"""In-situ calibration of a mounted FT sensor from the weight of what it carries.

Model per wrench component i (docs/procedures.md, in-situ calibration):

    f_i = C_i . v + b_i + k_i (T - T0),

v the six raw channels (counts), b_i = -C_i . o the offset term (o the offset in counts)
and k_i a temperature coefficient (optional). The expected wrenches f come from the arm
model (:mod:`calib.robot`). The fit is a linear least squares regularised towards the
prior (workbench) matrix, offset and temperature terms not penalised:

    min  sum_rows |f_expected - f|^2 + lambda |C - C_prior|^2.

It is solved from normal equations accumulated chunk by chunk (X^T X is p x p, p = 7 or
8), so a log of millions of rows never becomes a giant regressor, with the columns scaled
to order one for conditioning. The same sums over the held-out rows give the held-out
error of any coefficients without a second pass over the data.

The package: :mod:`.equations` (the normal equations and their solves), :mod:`.folds`
(cross-validation folds by time and by posture), :mod:`.fit` (the fit of one log and the
choice of each axis's lambda),
:mod:`.suspects` (the robust provisional fit that finds stretches the model cannot
explain), :mod:`.uncertainty` (standard errors that hold under correlated residuals),
:mod:`.validity` (excitation, probes at the loads of service, identifiability),
:mod:`.unmodelled` (is the residual a mass missing from the model?), :mod:`.plausibility`
(is the new matrix one a sensor in service could need?) and
:mod:`.verdict` (the checks). Every function is pure; the results are frozen
dataclasses with a JSON-safe ``summary()``.
"""

from .equations import (
    CHUNK_ROWS,
    CentredRows,
    NormalEquations,
    Samples,
    accumulate,
    check_rows,
    column_scale,
    condition_number,
    deviation_scale,
    reference_row,
    noise_counts,
    offset_counts,
    predict,
    prior_coefficients,
    regressor,
    solve,
)
from .fit import (
    MODEL_TITLES,
    MODELS,
    AxisChoice,
    FitSettings,
    InsituFit,
    Prior,
    Validation,
    choose_per_axis,
    evaluate,
    fit_insitu,
    per_axis,
)
from .folds import (
    BlockedFolds,
    PostureFolds,
    blocked_folds,
    cross_validated_sse,
    fold_sse,
    posture_folds,
    recordings,
)
from .suspects import find_suspects, robust_fit
from .validity import (
    PROBE_CHANGE_SHARE,
    PROBE_Z,
    VALIDITY_ADVICE,
    WEAK_DIRECTION_RATIO,
    Excitation,
    Probe,
    ServiceLoads,
    Validity,
    excitation,
    identifiability,
    load_excitation,
    load_space,
    log_loads,
    service_loads,
    validity,
    validity_probes,
    weak_direction_moves,
)
from .plausibility import Plausibility, plausibility
from .unmodelled import UnmodelledMass, rows_used, unmodelled_mass
from .uncertainty import block_covariance, error_blocks, inverse_system, matrix_std, median_step
from .verdict import verdict

__all__ = [
    "CHUNK_ROWS",
    "CentredRows",
    "NormalEquations",
    "Samples",
    "accumulate",
    "check_rows",
    "column_scale",
    "condition_number",
    "deviation_scale",
    "reference_row",
    "noise_counts",
    "offset_counts",
    "predict",
    "prior_coefficients",
    "regressor",
    "solve",
    "MODEL_TITLES",
    "MODELS",
    "AxisChoice",
    "FitSettings",
    "InsituFit",
    "Prior",
    "Validation",
    "choose_per_axis",
    "evaluate",
    "fit_insitu",
    "per_axis",
    "PROBE_CHANGE_SHARE",
    "PROBE_Z",
    "VALIDITY_ADVICE",
    "WEAK_DIRECTION_RATIO",
    "Excitation",
    "Probe",
    "ServiceLoads",
    "Validity",
    "excitation",
    "load_excitation",
    "load_space",
    "identifiability",
    "log_loads",
    "service_loads",
    "validity",
    "validity_probes",
    "weak_direction_moves",
    "BlockedFolds",
    "PostureFolds",
    "blocked_folds",
    "cross_validated_sse",
    "fold_sse",
    "posture_folds",
    "recordings",
    "find_suspects",
    "robust_fit",
    "block_covariance",
    "error_blocks",
    "median_step",
    "inverse_system",
    "matrix_std",
    "verdict",
    "Plausibility",
    "plausibility",
    "UnmodelledMass",
    "rows_used",
    "unmodelled_mass",
]
