#!/usr/bin/env python3
"""The spectrum's floor on a snapshot: is it the flow or the estimator?

Usage: python3 scripts/spectrum-floor.py SNAPSHOT_DIR [N_GRID]
(SNAPSHOT_DIR: a `--snapshot-format npy` folder with x.npy, v.npy, rho.npy; numpy only.)

For the snapshot's own positions and volumes m/rho it prints the shell sums
E(k) = sum over the shell of |V(k)|^2 / 2 of three velocity fields:
  flow      the snapshot's velocities,
  smooth    a band-limited random field with E ~ k^-2 for |k| <= 12, evaluated exactly
            at the particles (its exact shell sums on the grid are printed as `exact`),
  shuffled  the snapshot's velocities permuted among the particles (uncorrelated),
each through the two estimators of the spectrum stage (src/stats/spectrum.rs):
  deposit   the M4' deposit sum_j V_j v_j W(X - x_j) / D^3,
  interp    the normalised SPH interpolation with h_j = 2 V_j^(1/3) (Lucy kernel),
            divided by its lattice transfer (the same interpolation of the same smooth
            field from the n^3 lattice, shell by shell).
A floor that the smooth field shows as much as the flow is the estimator's, not the flow's.
This is a slow, independent re-implementation (numpy), not the stage's code.
"""
import sys

import numpy as np

L = 2 * np.pi


def m4(s):
    s = np.abs(s)
    return np.where(s < 1, 1 - 2.5 * s**2 + 1.5 * s**3, np.where(s < 2, 0.5 * (2 - s) ** 2 * (1 - s), 0.0))


def lucy(q):
    return np.where(q < 1, (1 + 3 * q) * (1 - q) ** 3, 0.0)


def shell_sums(u, ng):
    V = np.fft.fftn(u, axes=(1, 2, 3)) / ng**3
    k = np.fft.fftfreq(ng, 1 / ng)
    kx, ky, kz = np.meshgrid(k, k, k, indexing="ij")
    shell = np.floor(np.sqrt(kx**2 + ky**2 + kz**2) + 0.5).astype(int)
    return np.bincount(shell.ravel(), (0.5 * (np.abs(V) ** 2).sum(0)).ravel())


def deposit(x, q, ng):
    d = L / ng
    s = x / d
    base = np.floor(s).astype(int) - 1
    g = np.zeros((q.shape[1], ng, ng, ng))
    for tz in range(4):
        for ty in range(4):
            for tx in range(4):
                node = base + np.array([tx, ty, tz])
                w = m4(s[:, 0] - node[:, 0]) * m4(s[:, 1] - node[:, 1]) * m4(s[:, 2] - node[:, 2])
                idx = np.mod(node, ng)
                for c in range(q.shape[1]):
                    np.add.at(g[c], (idx[:, 0], idx[:, 1], idx[:, 2]), w * q[:, c])
    return g / d**3


def scatter(x, q, h, ng):
    d = L / ng
    reach = int(np.ceil(h.max() / d))
    base = np.floor(x / d).astype(int)
    g = np.zeros((q.shape[1], ng, ng, ng))
    for oz in range(-reach, reach + 2):
        for oy in range(-reach, reach + 2):
            for ox in range(-reach, reach + 2):
                node = base + np.array([ox, oy, oz])
                w = lucy(np.sqrt(((node * d - x) ** 2).sum(1)) / h) / h**3
                inside = w > 0
                if inside.any():
                    idx = np.mod(node[inside], ng)
                    for c in range(q.shape[1]):
                        np.add.at(g[c], (idx[:, 0], idx[:, 1], idx[:, 2]), w[inside] * q[inside, c])
    return g


def interpolated(x, vol, vel, ng, eta=2.0):
    h = eta * np.cbrt(vol)
    den = scatter(x, vol[:, None], h, ng)[0]
    num = scatter(x, vol[:, None] * vel, h, ng)
    return shell_sums(np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0), ng)


def smooth_field(kmax=12, seed=1):
    rng = np.random.default_rng(seed)
    r = np.arange(-kmax, kmax + 1)
    ks = np.array([(a, b, c) for a in r for b in r for c in r if 0 < a * a + b * b + c * c <= kmax * kmax], float)
    kk = np.sqrt((ks**2).sum(1))
    amp = rng.normal(size=(len(ks), 3)) + 1j * rng.normal(size=(len(ks), 3))
    amp -= ks * ((amp * ks).sum(1) / kk**2)[:, None]
    amp *= (kk**-2.0 / (4 * np.pi * kk**2))[:, None] ** 0.5 * 0.3

    def at(p):
        return np.concatenate([np.real(np.exp(1j * (p[i : i + 4096] @ ks.T)) @ amp) for i in range(0, len(p), 4096)])

    return at


def main():
    snap = sys.argv[1]
    x, v, rho = (np.load(f"{snap}/{n}.npy") for n in ("x", "v", "rho"))
    n_part = len(rho)
    n = round(n_part ** (1 / 3))
    ng = int(sys.argv[2]) if len(sys.argv) > 2 else n
    vol = (L**3 / n_part) / rho
    field = smooth_field()
    g = np.arange(ng) * L / ng
    grid = np.stack([a.ravel() for a in np.meshgrid(g, g, g, indexing="ij")], 1)
    exact = shell_sums(field(grid).T.reshape(3, ng, ng, ng), ng)
    dx = L / n
    lattice = (np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5) * dx
    # The transfer where the field has modes (|k| <= 12); beyond, the stage's own lattice
    # transfer is not at hand here, so those shells are not divided (NaN).
    has = exact > 1e-20 * exact.max()
    transfer = np.where(has, interpolated(lattice, np.full(n_part, dx**3), field(lattice), ng) / np.where(has, exact, 1.0), np.nan)
    kmax = min(ng // 2, 12)
    print("k          " + " ".join(f"{k:9d}" for k in range(1, kmax + 1)))
    print("exact      " + " ".join(f"{e:9.2e}" for e in exact[1 : kmax + 1]))
    print("transfer   " + " ".join(f"{t:9.3f}" for t in transfer[1 : kmax + 1]))
    print("(the smooth field's exact shell sums, and the interpolation's lattice transfer)")
    rng = np.random.default_rng(2)
    for name, vel in (("flow", v), ("smooth", field(x)), ("shuffled", v[rng.permutation(n_part)])):
        dep = shell_sums(deposit(x, vol[:, None] * vel, ng), ng)
        itp = interpolated(x, vol, vel, ng) / transfer
        print(f"{name:9s}  E_k = {0.5 * (vel ** 2).sum(1).mean():.4g}")
        print("  deposit  " + " ".join(f"{e:9.2e}" for e in dep[1 : kmax + 1]))
        print("  interp   " + " ".join(f"{e:9.2e}" for e in itp[1 : kmax + 1]))


if __name__ == "__main__":
    main()
