"""Fixed-step RK4 over a batch: a numpy version (the whole batch per array operation) and a numba
version (one compiled loop per member, members in parallel).  Both take the diagram's glue
functions; they know nothing of what the states mean beyond which slices are unit-norm.

Contract of both ``advance`` functions: integrate ``n_steps`` steps of ``dt`` from ``t0`` on the
members not yet ``failed``; after step k (1-based) with ``(step0 + k) % rec_every == 0`` record the
signals ``probe`` into ``rec[(step0 + k) // rec_every - rec_base]``.  A member whose state becomes
non-finite keeps its last finite state, gets ``failed[b] = True`` and ``fail_time[b]`` = the start
time of the failing step, and is skipped from then on.
"""
from __future__ import annotations

import numpy as np


def _renormalise(x, unit_norm):
    for off, size in unit_norm:
        seg = x[off:off + size]
        seg /= np.sqrt(np.sum(seg * seg, axis=0))


def advance_numpy(outputs, rhs, t0, dt, n_steps, X, Y, PAR, unit_norm, failed, fail_time,
                  rec=None, probe=None, step0=0, rec_every=0, rec_base=0):
    """Batched RK4 with numpy: arrays are (N, size); kernels see the transposes (size, N)."""
    active = ~failed
    if not active.any():
        return
    idx = np.flatnonzero(active)
    x = np.ascontiguousarray(X[idx].T)
    y = np.ascontiguousarray(Y[idx].T)
    par = np.ascontiguousarray(PAR[idx].T)
    k1, k2, k3, k4 = (np.zeros_like(x) for _ in range(4))
    alive = np.ones(len(idx), dtype=bool)
    with np.errstate(all="ignore"):
        for s in range(n_steps):
            t = t0 + s * dt
            rhs(t, x, y, par, k1)
            rhs(t + 0.5 * dt, x + 0.5 * dt * k1, y, par, k2)
            rhs(t + 0.5 * dt, x + 0.5 * dt * k2, y, par, k3)
            rhs(t + dt, x + dt * k3, y, par, k4)
            xn = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            _renormalise(xn, unit_norm)
            bad = ~np.all(np.isfinite(xn), axis=0) & alive
            if bad.any():
                fail_time[idx[bad]] = t
                failed[idx[bad]] = True
                alive &= ~bad
                xn[:, bad] = x[:, bad]
            x = np.where(alive, xn, x)
            if rec is not None and (step0 + s + 1) % rec_every == 0:
                outputs(t + dt, x, y, par)
                rec[(step0 + s + 1) // rec_every - rec_base][idx] = y[probe].T
    outputs(t0 + n_steps * dt, x, y, par)
    X[idx] = x.T
    Y[idx] = y.T


def advance(t0, dt, n_steps, X, Y, PAR, unit_norm, failed, fail_time, rec, probe, step0, rec_every, rec_base):
    """Template of the compiled RK4 loop: its source is copied into each diagram's glue module,
    where ``rhs`` and ``outputs`` are that diagram's compiled glue (so numba can cache it)."""
    N, nx = X.shape
    for b in numba.prange(N):  # noqa: F821 (numba is imported in the glue module)
        if failed[b]:
            continue
        x = X[b].copy()
        y = Y[b]
        par = PAR[b]
        k1 = np.zeros(nx)
        k2 = np.zeros(nx)
        k3 = np.zeros(nx)
        k4 = np.zeros(nx)
        xt = np.empty(nx)
        for s in range(n_steps):
            t = t0 + s * dt
            rhs(t, x, y, par, k1)
            for i in range(nx):
                xt[i] = x[i] + 0.5 * dt * k1[i]
            rhs(t + 0.5 * dt, xt, y, par, k2)
            for i in range(nx):
                xt[i] = x[i] + 0.5 * dt * k2[i]
            rhs(t + 0.5 * dt, xt, y, par, k3)
            for i in range(nx):
                xt[i] = x[i] + dt * k3[i]
            rhs(t + dt, xt, y, par, k4)
            for i in range(nx):
                xt[i] = x[i] + (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            for j in range(unit_norm.shape[0]):
                off, size = unit_norm[j, 0], unit_norm[j, 1]
                nrm = 0.0
                for i in range(off, off + size):
                    nrm += xt[i] * xt[i]
                nrm = np.sqrt(nrm)
                for i in range(off, off + size):
                    xt[i] /= nrm
            ok = True
            for i in range(nx):
                if not np.isfinite(xt[i]):
                    ok = False
            if not ok:
                failed[b] = True
                fail_time[b] = t
                break
            for i in range(nx):
                x[i] = xt[i]
            if rec_every > 0 and (step0 + s + 1) % rec_every == 0:
                outputs(t + dt, x, y, par)
                r = (step0 + s + 1) // rec_every - rec_base
                for i in range(probe.shape[0]):
                    rec[r, b, i] = y[probe[i]]
        outputs(t0 + n_steps * dt, x, y, par)
        for i in range(nx):
            X[b, i] = x[i]


def all_outputs(t, X, Y, PAR):
    """Template: evaluate the glue's ``outputs`` for every member."""
    for b in range(X.shape[0]):
        outputs(t, X[b], Y[b], PAR[b])


def compiled_entry_points() -> str:
    """Source of the compiled entry points appended to a diagram's glue module."""
    import inspect
    return "\n\nimport numba\nimport numpy as np\n\n\n" + inspect.getsource(advance) + "\n\n" + inspect.getsource(all_outputs)
