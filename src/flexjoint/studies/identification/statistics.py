"""Estimates with honest statistics: weighted least squares, its covariance robust to correlated
residuals, the regressor's condition number, and what the data cannot tell apart.

The residuals of a regression on filtered, differentiated signals are correlated in time, so
the textbook covariance sigma^2 (A^T A)^-1 would claim too much. The covariance here is the
Newey-West sandwich (Econometrica 55, 1987): (A^T A)^-1 S (A^T A)^-1, where S sums the
autocovariances of the per-sample scores a_t e_t over lags up to L with Bartlett weights
1 - l / (L + 1), and L is Andrews' AR(1) plug-in bandwidth (Econometrica 59, 1991). The 95 %
interval is the estimate +- t_{0.975, N - p} standard errors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...util.errors import InputError

#: A parameter whose standard error exceeds this fraction of its estimate is named in a warning.
WARN_RELATIVE_SE = 0.10
#: Singular values of the column-scaled regressor below this fraction of the largest are zero.
RANK_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Estimate:
    """One identified parameter: its value, standard error and 95 % interval.

    Attributes
    ----------
    name : str
        ``K_1``, ``J_2``, ``B_3``, ``Fc_1``, or a base inertial parameter's name.
    value, se, low, high : float
        Estimate, standard error, and the 95 % interval [low, high], in ``unit``.
    unit : str
    """

    name: str
    value: float
    se: float
    low: float
    high: float
    unit: str

    @property
    def relative_se(self) -> float:
        return abs(self.se / self.value) if self.value != 0 else float("inf")


@dataclass(frozen=True)
class Fit:
    """A solved regression: estimates, their covariance, and how well the data determine them.

    Attributes
    ----------
    estimates : tuple of Estimate
    covariance : ndarray (p, p)
    condition_number : float
        Of the (weighted) regressor with its columns scaled to unit norm, so units do not count.
    rows : int
        Equations used.
    dof : int
        rows - parameters.
    bandwidth : int
        Newey-West lag window L, in rows.
    residual_rms : dict
        Per equation group, the RMS residual (in its own unit).
    warnings : list of str
    """

    estimates: tuple
    covariance: np.ndarray
    condition_number: float
    rows: int
    dof: int
    bandwidth: int
    residual_rms: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)

    def __getitem__(self, name: str) -> Estimate:
        for e in self.estimates:
            if e.name == name:
                return e
        raise KeyError(name)

    @property
    def values(self) -> np.ndarray:
        return np.array([e.value for e in self.estimates])


def column_scaled(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(a with unit-norm columns, the norms); a zero column keeps norm 1 (it stays zero)."""
    norms = np.linalg.norm(a, axis=0)
    safe = np.where(norms > 0, norms, 1.0)
    return a / safe, safe


def check_rank(a: np.ndarray, names: list[str], what: str = "DATA", hint: str = "") -> float:
    """The condition number of ``a`` (columns scaled to unit norm), or an InputError naming the
    parameters the data cannot determine (a zero column, or the null space of a singular
    regressor)."""
    norms = np.linalg.norm(a, axis=0)
    zero = [nm for nm, v in zip(names, norms) if not v > 0]
    if zero:
        raise InputError(what, f"the regressor is rank-deficient: the data do not excite {', '.join(zero)} (their "
                               f"columns are zero){hint}; these parameters cannot be identified")
    scaled, _ = column_scaled(a)
    _, sv, vt = np.linalg.svd(scaled, full_matrices=False)
    if sv[-1] <= RANK_TOLERANCE * sv[0]:
        null = vt[sv <= RANK_TOLERANCE * sv[0]]
        weight = np.max(np.abs(null), axis=0)
        involved = [nm for nm, v in zip(names, weight) if v > 0.1]
        raise InputError(what, f"the regressor is rank-deficient ({int(np.sum(sv <= RANK_TOLERANCE * sv[0]))} "
                               f"direction(s) unexcited): {', '.join(involved)} cannot be told apart by these "
                               f"data{hint}; excite the arm more (flexjoint excite) or fix some of them")
    return float(sv[0] / sv[-1])


def bandwidth(scores: np.ndarray) -> int:
    """Andrews' (1991) AR(1) plug-in lag window for the Bartlett kernel, from the per-row scores."""
    rows = scores.shape[0]
    x = scores - scores.mean(axis=0)
    num = np.sum(x[1:] * x[:-1], axis=0)
    den = np.sum(x[:-1] ** 2, axis=0)
    rho = np.clip(np.divide(num, den, out=np.zeros_like(num), where=den > 0), -0.97, 0.97)
    var = np.sum(x**2, axis=0) / rows * (1 - rho**2)
    top = np.sum(4 * rho**2 * var**2 / ((1 - rho) ** 6 * (1 + rho) ** 2))
    bottom = np.sum(var**2 / (1 - rho) ** 4)
    alpha = top / bottom if bottom > 0 else 0.0
    return int(min(max(np.floor(1.1447 * (alpha * rows) ** (1.0 / 3.0)), 1), rows // 4))


def newey_west(scores: np.ndarray, lags: int) -> np.ndarray:
    """sum_{|l| <= L} (1 - |l| / (L + 1)) sum_t g_t g_{t-l}^T of the scores g (rows x p): G^T W G
    with W the symmetric Toeplitz matrix of the Bartlett weights, W G by FFT convolution."""
    from scipy.signal import fftconvolve

    if lags < 1:
        return scores.T @ scores
    kernel = 1.0 - np.abs(np.arange(-lags, lags + 1)) / (lags + 1.0)
    smoothed = fftconvolve(scores, kernel[:, None], mode="same", axes=0)
    s = scores.T @ smoothed
    return 0.5 * (s + s.T)


def sandwich(jac: np.ndarray, scores: np.ndarray, rows: int, params: int) -> tuple[np.ndarray, int]:
    """(Newey-West covariance of a least-squares estimate with Jacobian ``jac`` (rows x p,
    weighted) and per-time scores (times x p), its lag window)."""
    scaled, norms = column_scaled(jac)  # unit-free: parameters of very different sizes
    lags = bandwidth(scores / norms)
    bread = np.linalg.inv(scaled.T @ scaled)
    meat = newey_west(scores / norms, lags) * rows / max(rows - params, 1)
    return bread @ meat @ bread / np.outer(norms, norms), lags


def cluster_jackknife(jac: np.ndarray, resid: np.ndarray, clusters: int) -> np.ndarray:
    """The covariance of a least-squares estimate whose residuals are correlated within each of
    ``clusters`` equal consecutive blocks of rows (and independent between them): the
    linearised delete-one-cluster jackknife (the CR3 sandwich, Bell & McCaffrey 2002),
    (G - 1) / G sum_g d_g d_g^T with d_g = (A^T A - A_g^T A_g)^-1 A_g^T e_g the change of the
    estimate without block g. It accounts for the leverage of each block, which the plain
    cluster sandwich ignores (it is too small when the blocks are few)."""
    scaled, norms = column_scaled(jac)
    info = scaled.T @ scaled
    blocks = scaled.reshape(clusters, -1, scaled.shape[1])
    errors = resid.reshape(clusters, -1)
    change = np.array([np.linalg.solve(info - a.T @ a, a.T @ e) for a, e in zip(blocks, errors)])
    return (change.T @ change) * (clusters - 1) / clusters / np.outer(norms, norms)


def estimates(names: list[str], units: list[str], values: np.ndarray, cov: np.ndarray, dof: int) -> tuple:
    from scipy.stats import t as student

    quantile = float(student.ppf(0.975, max(dof, 1)))
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return tuple(Estimate(nm, float(v), float(s), float(v - quantile * s), float(v + quantile * s), u)
                 for nm, u, v, s in zip(names, units, values, se))


def warnings_for(est: tuple, names: list[str] | None = None) -> list[str]:
    """One line per parameter (of ``names``, default all) whose relative SE exceeds 10 %."""
    out = []
    for e in est:
        if (names is None or e.name in names) and e.relative_se > WARN_RELATIVE_SE:
            out.append(f"{e.name}: relative standard error {100 * e.relative_se:.3g} % > "
                       f"{100 * WARN_RELATIVE_SE:g} %: the data hardly excite it")
    return out


@dataclass(frozen=True)
class Equations:
    """One group of equations of the stacked regression: rows ``a`` (T x p) and left-hand side
    ``y`` (T), one row per regression time (every group has the same T times)."""

    name: str
    a: np.ndarray
    y: np.ndarray


def weighted_least_squares(groups: list[Equations], names: list[str], units: list[str],
                           what: str = "DATA", hint: str = "", iterations: int = 2) -> Fit:
    """Solve the stacked groups, each weighted by the inverse of its residual RMS (two-step
    feasible weighted least squares), with the Newey-West covariance over the shared times."""
    p = len(names)
    times = groups[0].y.size
    # first pass: each group scaled by the size of its left-hand side (or of its rows), unit-free
    scale = np.array([np.sqrt(np.mean(g.y**2)) or np.sqrt(np.mean(g.a**2)) or 1.0 for g in groups])
    weights = 1.0 / scale
    for step in range(iterations + 1):
        a = np.vstack([w * g.a for w, g in zip(weights, groups)])
        y = np.concatenate([w * g.y for w, g in zip(weights, groups)])
        cond = check_rank(a, names, what, hint)
        scaled, norms = column_scaled(a)
        x = np.linalg.lstsq(scaled, y, rcond=None)[0] / norms
        if step < iterations:  # reweight each group by its residual RMS
            rms = np.array([np.sqrt(np.mean((g.y - g.a @ x) ** 2)) for g in groups])
            weights = 1.0 / np.maximum(rms, 1e-12 * scale)
    resid = y - a @ x
    scores = np.zeros((times, p))
    for k in range(len(groups)):
        rows = slice(k * times, (k + 1) * times)
        scores += a[rows] * resid[rows, None]
    cov, lags = sandwich(a, scores, a.shape[0], p)
    dof = a.shape[0] - p
    est = estimates(names, units, x, cov, dof)
    rms = {g.name: float(np.sqrt(np.mean((g.y - g.a @ x) ** 2))) for g in groups}
    return Fit(est, cov, cond, a.shape[0], dof, lags, rms, warnings_for(est))
