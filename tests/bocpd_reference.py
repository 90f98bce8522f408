"""An independent NumPy reference of exact BOCPD, written from Adams & MacKay (2007) and
Murphy's conjugate-Gaussian notes, to check the Rust core against. Deliberately naive:
every step recomputes each run's posterior from its raw window with dense linear algebra."""

from __future__ import annotations

import numpy as np

from scipy_free_special import gammaln


def niw_log_predictive(window: np.ndarray, x: np.ndarray, mean0, kappa0, dof0, scale0) -> float:
    """log p(x | window) under NIW(mean0, kappa0, dof0, scale0), via the posterior parameters."""
    d = x.size
    n = window.shape[0]
    if n:
        xbar = window.mean(axis=0)
        centred = window - xbar
        scatter = centred.T @ centred
    else:
        xbar = np.zeros(d)
        scatter = np.zeros((d, d))
    kappa = kappa0 + n
    dof = dof0 + n
    mean = (kappa0 * mean0 + n * xbar) / kappa
    diff = (xbar - mean0)[:, None]
    scale = scale0 + scatter + (kappa0 * n / kappa) * (diff @ diff.T)
    v = dof - d + 1
    sigma = scale * (kappa + 1) / (kappa * v)
    _, logdet = np.linalg.slogdet(sigma)
    r = x - mean
    q = r @ np.linalg.solve(sigma, r)
    return float(
        gammaln((v + d) / 2)
        - gammaln(v / 2)
        - d / 2 * np.log(v * np.pi)
        - logdet / 2
        - (v + d) / 2 * np.log1p(q / v)
    )


def normal_gamma_log_predictive(window, x, mean0, kappa0, alpha0, beta0) -> float:
    """Sum over channels of the univariate Normal-Gamma Student-t predictive."""
    n = window.shape[0]
    xbar = window.mean(axis=0) if n else np.zeros_like(x)
    ss = ((window - xbar) ** 2).sum(axis=0) if n else np.zeros_like(x)
    kappa = kappa0 + n
    alpha = alpha0 + n / 2
    mean = (kappa0 * mean0 + n * xbar) / kappa
    beta = beta0 + ss / 2 + kappa0 * n * (xbar - mean0) ** 2 / (2 * kappa)
    nu = 2 * alpha
    s2 = beta * (kappa + 1) / (alpha * kappa)
    z = (x - mean) ** 2 / (nu * s2)
    return float(
        np.sum(
            gammaln((nu + 1) / 2)
            - gammaln(nu / 2)
            - 0.5 * np.log(nu * np.pi * s2)
            - (nu + 1) / 2 * np.log1p(z)
        )
    )


def exact_posterior(data: np.ndarray, log_predictive, hazard: float) -> np.ndarray:
    """(T, T) matrix: row t-1 holds P(r_t = r | x_1..t), r = 0..t-1."""
    T = data.shape[0]
    post = np.zeros((T, T))
    post[0, 0] = 1.0
    log_mass = np.array([0.0])  # index r: run length r
    for t in range(1, T):
        x = data[t]
        # run length r at t-1 holds frames t-1-r .. t-1
        lp = np.array([log_predictive(data[t - 1 - r : t], x) for r in range(t)])
        grow = log_mass + np.log1p(-hazard) + lp
        new = np.logaddexp.reduce(log_mass) + np.log(hazard) + log_predictive(data[0:0], x)
        log_mass = np.concatenate([[new], grow])
        log_mass -= np.logaddexp.reduce(log_mass)
        post[t, : t + 1] = np.exp(log_mass)
    return post
