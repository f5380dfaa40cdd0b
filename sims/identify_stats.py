"""What a fit's data determine: standard errors, correlations, and the parameter combinations the
data leave free (identifiability).

With J the Jacobian of the sigma-scaled residuals at the fit and s² = Σr² / (m - p), the covariance
is cov = s² (JᵀJ)⁻¹.  Whether a parameter is *determined* must not hang on s² alone: on noise-free
data s² ~ 1e-16 makes every ± tight, even along a direction the data cannot see.  So the test asks
how well the data would pin each direction at their *stated* accuracy (s² floored at 1): in
relative units (each parameter scaled by its value, or 1 % of its range near zero), the SVD
J·diag(w) = U Σ Vᵀ gives the combinations v_i and their standard deviations max(s², 1)^½ / σ_i.
A combination is undetermined when that exceeds :data:`REL_TOL` (10 % of the values), or when it is
numerically singular; the parameters with a large share in it are named, and no ± is claimed for
them.  Pairs with |corr| > :data:`CORR_TOL` are listed as well."""
from __future__ import annotations

import numpy as np

#: a combination known to worse than this (1 σ, relative to the values, at the stated accuracy) is
#: not determined by the data
REL_TOL = 0.1
#: |correlation| above this: the pair is reported as nearly inseparable
CORR_TOL = 0.99
#: a parameter with at least this share (|component| of the unit combination) is named in it
SHARE = 0.3


def triangular(J):
    """(R, Q or None): J = QR with R p x p upper triangular.  From the Cholesky factor of JᵀJ (one
    pass over J, p x p work after it; Q then not formed) where JᵀJ is well conditioned
    (cond < 1e10: R's singular values, J's, to ~1e-6 relative of the smallest), else the
    orthogonal factorisation of J itself (Q returned)."""
    J = np.asarray(J, dtype=float)
    JtJ = J.T @ J
    try:
        if np.linalg.cond(JtJ) > 1e10:
            raise np.linalg.LinAlgError
        return np.linalg.cholesky(JtJ).T, None
    except np.linalg.LinAlgError:  # (nearly) singular
        Q, R = np.linalg.qr(J, mode="reduced")
        return R, Q


def scales(x, lo, hi) -> np.ndarray:
    """Relative units: |value|, or 1 % of the bounds' width for a value near zero."""
    return np.maximum(np.abs(x), 0.01 * (np.asarray(hi, float) - np.asarray(lo, float)))


def determination(J, r, x, lo, hi) -> dict:
    """Standard errors, correlation matrix and the undetermined combinations at the fit ``x``."""
    J, r, x = (np.asarray(a, dtype=float) for a in (J, r, x))
    m, p = J.shape
    dof = max(m - p, 1)
    s2 = float(r @ r / dof) if m > p else 1.0  # with no redundancy the residual says nothing of the noise
    JtJ = J.T @ J
    cond = float(np.linalg.cond(JtJ)) if p else 0.0
    cov = s2 * np.linalg.pinv(JtJ, rcond=1e-15)
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    d = np.where(std > 0, std, 1.0)
    corr = np.clip(cov / np.outer(d, d), -1.0, 1.0)
    w = scales(x, lo, hi)
    undetermined = []
    if p:
        # J·diag(w) = Q·R·diag(w): the singular values and V of the p x p R·diag(w), not of the tall J
        _, sv, Vt = np.linalg.svd((triangular(J)[0] if m >= p else J) * w[None, :], full_matrices=False)
        if len(sv) < p:  # fewer data than parameters: the rest of the space is free
            Vt = np.linalg.svd(np.vstack([J * w[None, :], np.zeros((p - len(sv), p))]), full_matrices=False)[2]
        sv = np.concatenate([sv, np.zeros(p - len(sv))])
        floor = max(s2, 1.0) ** 0.5
        for i in np.argsort(sv):
            rel = floor / sv[i] if sv[i] > 0 else np.inf
            if rel <= REL_TOL and sv[i] > 1e-12 * sv.max():
                continue
            v = Vt[i] / np.abs(Vt[i]).max() * np.sign(Vt[i][np.argmax(np.abs(Vt[i]))])
            v = v / np.linalg.norm(v)
            undetermined.append({"combination": v, "std_relative": float(rel),
                                 "involved": [k for k in range(p) if abs(v[k]) >= SHARE]})
    pairs = [(a, b, float(corr[a, b])) for a in range(p) for b in range(a + 1, p) if abs(corr[a, b]) > CORR_TOL]
    free = sorted({k for u in undetermined for k in u["involved"]})
    return {"residuals": r, "jacobian": J, "s2": s2, "dof": dof, "cov": cov, "std": std, "corr": corr,
            "cond": cond, "undetermined": undetermined, "correlated": pairs, "free": free,
            "identifiable": bool(m >= p and not undetermined)}
