#!/usr/bin/env python3
"""The 3D solve (issue #8) against scipy's least_squares on the same problems.

    troupe bench --scipy /tmp/r3d --people 14 --frames 1800 --cameras 10
    python3 benches/recon3d_scipy.py /tmp/r3d [--x-scale jac|1]

`troupe bench --scipy` writes each person's problem (float64 .npy: observations, variables, the
per-frame initial joints and limb lengths, cameras) and troupe's own solve of it (one thread,
seconds, initial and final cost). This script builds the same energy in numpy —

  E = Σ_obs Σ_{u,v} w·c²·ln(1 + e²/c²)     e = (project(x) − pixel)/σ_I, Cauchy scale c
    + Σ ((x_{t+1} − x_t)·fps/σ_M)²        constant velocity
    + Σ ((L̄_q − |x_a − x_b|)/σ_L)²        limb lengths against the person's mean
    + Σ ((|l| − |r|)/σ_S)²                left/right symmetry

— checks that it agrees with troupe's cost at troupe's start and end points, and minimises it
with scipy.optimize.least_squares (method 'trf', the analytic sparse Jacobian, the Cauchy loss as
a per-residual callable, lsmr), one thread. Prints both times, both final costs and the ratios.
"""
import argparse
import json
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402
from scipy.sparse import csr_matrix  # noqa: E402

BEHIND = 1e3  # troupe's residual for a point behind the camera (src/recon3d/solve.rs)


class Problem:
    def __init__(self, d):
        ld = lambda n: np.load(os.path.join(d, n))  # noqa: E731
        self.info = json.load(open(os.path.join(d, "problem.json")))
        p = self.info["params"]
        self.sig_i, self.sig_l, self.sig_s, self.sig_m = (
            p["sigma_image"], p["sigma_limb"], p["sigma_symmetry"], p["sigma_motion"])
        self.c = p["robust"]
        self.fps = self.info["fps"]
        obs = ld("observations.npy")
        self.ovar = obs[:, 0].astype(np.int64)
        self.ocam = obs[:, 1].astype(np.int64)
        self.opix = obs[:, 2:4]
        self.ow = obs[:, 4]
        cams = ld("cameras.npy")
        self.K = cams[:, 0:9].reshape(-1, 3, 3)
        self.dist = cams[:, 9:14]
        self.R = cams[:, 14:23].reshape(-1, 3, 3)
        self.t = cams[:, 23:26]
        vars_ = ld("vars.npy").astype(np.int64)
        self.x0 = ld("x0.npy")
        self.l0 = ld("lengths0.npy")[:, 0]
        self.x_troupe = ld("x_troupe.npy")
        self.l_troupe = ld("lengths_troupe.npy")[:, 0]
        limbs = ld("limbs.npy").astype(np.int64)
        mirror = ld("mirror.npy").astype(np.int64)
        self.nv, self.nl = len(self.x0), len(self.l0)
        index = {(int(f), int(j)): v for v, (f, j) in enumerate(vars_)}
        # velocity pairs (v at t, w at t+1)
        mv = [(v, index[(f + 1, j)]) for (f, j), v in index.items() if (f + 1, j) in index]
        self.mv = np.array(mv, dtype=np.int64).reshape(-1, 2)
        # limb rows (frame, limb, va, vb) and symmetry rows (left row, right row)
        limb_rows, row_of = [], {}
        for f in sorted({f for f, _ in index}):
            for q, (a, b) in enumerate(limbs):
                if (f, a) in index and (f, b) in index:
                    row_of[(f, q)] = len(limb_rows)
                    limb_rows.append((q, index[(f, a)], index[(f, b)]))
        self.limb = np.array(limb_rows, dtype=np.int64).reshape(-1, 3)
        sym = [(row_of[(f, l)], row_of[(f, r)]) for (f, q) in row_of for (l, r) in mirror
               if q == l and (f, r) in row_of]
        self.sym = np.array(sym, dtype=np.int64).reshape(-1, 2)
        self.n_img = 2 * len(self.ovar)
        self._structure()

    def split(self, z):
        return z[: 3 * self.nv].reshape(-1, 3), z[3 * self.nv:]

    def _project(self, X):
        """Pixels (n,2), Jacobians (n,2,3), in-front mask — OpenCV radial-tangential model."""
        R, t, K, d = self.R[self.ocam], self.t[self.ocam], self.K[self.ocam], self.dist[self.ocam]
        xc = np.einsum("nij,nj->ni", R, X) + t
        z = xc[:, 2]
        front = z > 1e-9
        z = np.where(front, z, 1.0)
        nx, ny = xc[:, 0] / z, xc[:, 1] / z
        k1, k2, p1, p2, k3 = d.T
        r2 = nx * nx + ny * ny
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        drad = k1 + r2 * (2 * k2 + 3 * r2 * k3)
        dx = nx * rad + 2 * p1 * nx * ny + p2 * (r2 + 2 * nx * nx)
        dy = ny * rad + p1 * (r2 + 2 * ny * ny) + 2 * p2 * nx * ny
        fx, skew, cx, fy, cy = K[:, 0, 0], K[:, 0, 1], K[:, 0, 2], K[:, 1, 1], K[:, 1, 2]
        px = np.stack([fx * dx + skew * dy + cx, fy * dy + cy], axis=1)
        off = 2 * nx * ny * drad + 2 * p1 * nx + 2 * p2 * ny
        dd = np.stack([np.stack([rad + 2 * nx * nx * drad + 2 * p1 * ny + 6 * p2 * nx, off], 1),
                       np.stack([off, rad + 2 * ny * ny * drad + 6 * p1 * ny + 2 * p2 * nx], 1)], 1)
        iz = 1 / z
        zero = np.zeros_like(iz)
        dn = np.stack([np.stack([iz, zero, -nx * iz], 1), np.stack([zero, iz, -ny * iz], 1)], 1)
        kk = np.stack([np.stack([fx, skew], 1), np.stack([zero, fy], 1)], 1)
        J = np.einsum("nab,nbc,ncd,nde->nae", kk, dd, dn, R)
        return px, J, front

    def _limbs(self, X):
        d = X[self.limb[:, 1]] - X[self.limb[:, 2]]
        n = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
        return d / n[:, None], n

    def residuals(self, z):
        X, L = self.split(z)
        px, _, front = self._project(X[self.ovar])
        e = np.where(front[:, None], (px - self.opix) / self.sig_i, BEHIND).reshape(-1)
        m = ((X[self.mv[:, 1]] - X[self.mv[:, 0]]) * (self.fps / self.sig_m)).reshape(-1)
        _, n = self._limbs(X)
        lr = (L[self.limb[:, 0]] - n) / self.sig_l
        sr = (n[self.sym[:, 0]] - n[self.sym[:, 1]]) / self.sig_s
        return np.concatenate([e, m, lr, sr])

    def _structure(self):
        """COO rows/cols of the Jacobian, fixed; values filled by `jacobian`."""
        no, nm, nlr, ns = len(self.ovar), len(self.mv), len(self.limb), len(self.sym)
        rows, cols = [], []
        r_img = np.arange(2 * no).reshape(no, 2)
        rows.append(np.repeat(r_img, 3, axis=1).reshape(-1))
        cols.append(np.tile((3 * self.ovar[:, None] + np.arange(3)), (1, 2)).reshape(-1))
        base = 2 * no
        r_m = base + np.arange(3 * nm).reshape(nm, 3)
        for s in (0, 1):
            rows.append(r_m.reshape(-1))
            cols.append((3 * self.mv[:, s][:, None] + np.arange(3)).reshape(-1))
        base += 3 * nm
        r_l = base + np.arange(nlr)
        for s in (1, 2):
            rows.append(np.repeat(r_l, 3))
            cols.append((3 * self.limb[:, s][:, None] + np.arange(3)).reshape(-1))
        rows.append(r_l)
        cols.append(3 * self.nv + self.limb[:, 0])
        base += nlr
        r_s = base + np.arange(ns)
        for side in (0, 1):
            for s in (1, 2):
                rows.append(np.repeat(r_s, 3))
                cols.append((3 * self.limb[self.sym[:, side], s][:, None] + np.arange(3)).reshape(-1))
        self.jrows, self.jcols = np.concatenate(rows), np.concatenate(cols)
        self.m = base + ns

    def jacobian(self, z):
        X, _ = self.split(z)
        _, J, front = self._project(X[self.ovar])
        J = np.where(front[:, None, None], J, 0.0) / self.sig_i
        vals = [J.reshape(-1)]  # per observation: u row (3), v row (3)
        s = self.fps / self.sig_m
        vals += [np.full(3 * len(self.mv), -s), np.full(3 * len(self.mv), s)]
        u, _ = self._limbs(X)
        vals += [(-u / self.sig_l).reshape(-1), (u / self.sig_l).reshape(-1), np.full(len(self.limb), 1 / self.sig_l)]
        ul, ur = u[self.sym[:, 0]], u[self.sym[:, 1]]
        vals += [(ul / self.sig_s).reshape(-1), (-ul / self.sig_s).reshape(-1),
                 (-ur / self.sig_s).reshape(-1), (ur / self.sig_s).reshape(-1)]
        return csr_matrix((np.concatenate(vals), (self.jrows, self.jcols)), shape=(self.m, 3 * self.nv + self.nl))

    def loss(self, zz):
        """scipy's callable loss on z = f²: the confidence-weighted Cauchy on image rows, z elsewhere."""
        rho = np.empty((3, len(zz)))
        c2 = self.c * self.c
        w = np.repeat(self.ow, 2)
        zi = zz[: self.n_img]
        rho[0, : self.n_img] = w * c2 * np.log1p(zi / c2)
        rho[1, : self.n_img] = w / (1 + zi / c2)
        rho[2, : self.n_img] = -w / (c2 * (1 + zi / c2) ** 2)
        rho[0, self.n_img:] = zz[self.n_img:]
        rho[1, self.n_img:] = 1.0
        rho[2, self.n_img:] = 0.0
        return rho

    def energy(self, z):
        return float(self.loss(self.residuals(z) ** 2)[0].sum())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--x-scale", default="jac", help="least_squares x_scale: 'jac' or 1")
    ap.add_argument("--limit", type=int, default=0, help="only the first N people")
    a = ap.parse_args()
    people = sorted((d for d in os.listdir(a.dir) if d.startswith("person_")), key=lambda s: int(s.split("_")[1]))
    if a.limit:
        people = people[: a.limit]
    xs = a.x_scale if a.x_scale == "jac" else float(a.x_scale)
    print(f"scipy {scipy.__version__}, numpy {np.__version__}, least_squares(method='trf', loss=Cauchy callable, "
          f"tr_solver='lsmr', x_scale={xs!r}), one thread")
    tot_s = tot_t = 0.0
    worst = 0.0
    for name in people:
        pr = Problem(os.path.join(a.dir, name))
        tr = pr.info["troupe"]
        z0 = np.concatenate([pr.x0.reshape(-1), pr.l0])
        zt = np.concatenate([pr.x_troupe.reshape(-1), pr.l_troupe])
        e0, et = pr.energy(z0), pr.energy(zt)
        # the same energy on both sides, or the comparison means nothing
        for ours, theirs, what in ((e0, tr["initial_cost"], "initial"), (et, tr["final_cost"], "final")):
            if abs(ours - theirs) > 1e-6 * abs(theirs):
                sys.exit(f"{name}: numpy {what} energy {ours:.9e} differs from troupe's {theirs:.9e}")
        t = time.perf_counter()
        res = least_squares(pr.residuals, z0, jac=pr.jacobian, method="trf", loss=pr.loss, tr_solver="lsmr",
                            x_scale=xs)
        s = time.perf_counter() - t
        es = 2 * res.cost  # scipy's cost is ½ Σ ρ
        tot_s += s
        tot_t += tr["seconds"]
        rel = (et - es) / es
        worst = max(worst, rel)
        print(f"{name:>10}: {pr.nv:>6} joints {len(pr.ovar):>7} obs | E0 {e0:.6e} | scipy {es:.6e} in {s:7.2f} s "
              f"({res.nfev} evals, {res.status}) | troupe {et:.6e} in {tr['seconds']:6.3f} s "
              f"({tr['iterations']} steps) | troupe − scipy {100 * rel:+.3f} % | {s / tr['seconds']:5.1f}×")
    print(f"total: scipy {tot_s:.2f} s, troupe {tot_t:.3f} s (one thread each): troupe {tot_s / tot_t:.1f}× faster; "
          f"worst final-cost difference troupe − scipy {100 * worst:+.3f} %")


if __name__ == "__main__":
    main()
