#!/usr/bin/env python3
"""RCC (issue #7): `troupe cluster` against a numpy/scipy port of the reference on the same input.

    python3 benches/rcc_numpy.py [--n 20000] [--d 256] [--clusters 40] [--troupe PATH]

pyrcc (the authors' Python reference) is not on PyPI, so this is a port written from the paper and
the reference's definition (Shah & Koltun, PNAS 2017, Algorithm 1 and its reference code's
choices): exact k-NN (k = 10, scikit-learn), mutual-kNN edges ∪ the minimum spanning tree of the
kNN graph (scipy), w_pq = mean degree / √(deg_p deg_q), the Geman–McClure line processes
l_pq = (μ / (μ + ‖u_p − u_q‖²))², μ = 3·max edge² halved every 4 iterations until μ < δ (the mean
of the shortest 1 % of squared edges), λ = ‖X‖₂ / λ_max(L) (scipy eigsh), each step the sparse
solve (I + λ L) U = X with scipy's sparse direct solver (the reference's `\\`), and clusters =
connected components of the edges whose representatives ended closer than √δ.

The data: `--clusters` Gaussian blobs (unit noise, centres drawn N(0, 3²) per dimension, seed 0),
float32, written to a temporary .npy that `troupe cluster` reads. Prints both wall times, both
ARIs against the blob labels and the ARI between the two labelings. One thread each side for
BLAS (troupe uses its default rayon pool: the ratio is printed for both).
"""
import argparse
import os
import subprocess
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree  # noqa: E402
from scipy.sparse.linalg import eigsh, spsolve  # noqa: E402
from sklearn.metrics import adjusted_rand_score  # noqa: E402
from sklearn.neighbors import NearestNeighbors  # noqa: E402


def rcc(X, k=10, max_iter=100):
    n = len(X)
    t0 = time.perf_counter()
    X = X.astype(np.float64)
    nn = NearestNeighbors(n_neighbors=k + 1, algorithm="brute").fit(X)
    dist, idx = nn.kneighbors(X)
    idx, dist = idx[:, 1:], dist[:, 1:] ** 2
    rows = np.repeat(np.arange(n), k)
    knn = sp.csr_matrix((dist.reshape(-1) + 1e-300, (rows, idx.reshape(-1))), shape=(n, n))
    mutual = knn.multiply(knn.T > 0)  # both directions present
    sym = knn.maximum(knn.T)
    mst = minimum_spanning_tree(sym)
    graph = sp.triu(mutual.maximum(mutual.T) + (mst + mst.T), k=1).tocoo()
    # an edge in both keeps one copy: recompute its squared length from X
    p, q = graph.row, graph.col
    e2 = ((X[p] - X[q]) ** 2).sum(1)
    t_graph = time.perf_counter() - t0
    deg = np.bincount(np.concatenate([p, q]), minlength=n).astype(np.float64)
    w = deg.mean() / np.sqrt(deg[p] * deg[q])
    srt = np.sort(e2)
    delta = srt[: max(len(srt) // 100, 1)].mean()
    mu = 3.0 * srt[-1]
    xi = np.linalg.norm(X, 2)

    def laplacian(weights):
        a = sp.coo_matrix((weights, (p, q)), shape=(n, n))
        a = a + a.T
        return sp.diags(np.asarray(a.sum(1)).ravel()) - a

    def lam_of(weights):
        return xi / eigsh(laplacian(weights), k=1, which="LA", return_eigenvectors=False)[0]

    lam = lam_of(w)
    U = X.copy()
    eye = sp.identity(n, format="csc")
    it = 0
    for it in range(1, max_iter + 1):
        r2 = ((U[p] - U[q]) ** 2).sum(1)
        l = (mu / (mu + r2)) ** 2
        before = U
        U = spsolve((eye + lam * laplacian(w * l)).tocsc(), X)
        if it % 4 == 0 and mu >= delta:
            mu /= 2.0
            lam = lam_of(w * l)
        change = np.linalg.norm(U - before) / np.linalg.norm(X)
        if mu < delta and change < 1e-4:
            break
    r2 = ((U[p] - U[q]) ** 2).sum(1)
    keep = r2 < delta
    c = sp.coo_matrix((np.ones(keep.sum()), (p[keep], q[keep])), shape=(n, n))
    _, labels = connected_components(c, directed=False)
    return labels, it, len(p), t_graph, time.perf_counter() - t0 - t_graph


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--d", type=int, default=256)
    ap.add_argument("--clusters", type=int, default=40)
    ap.add_argument("--troupe", default=os.environ.get("TROUPE_BIN", "troupe"))
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    centres = rng.normal(0, 3, (a.clusters, a.d))
    truth = rng.integers(0, a.clusters, a.n)
    X = (centres[truth] + rng.normal(0, 1, (a.n, a.d))).astype(np.float32)
    with tempfile.TemporaryDirectory() as tmp:
        path, out = os.path.join(tmp, "x.npy"), os.path.join(tmp, "labels.npy")
        np.save(path, X)
        t = time.perf_counter()
        subprocess.run([a.troupe, "cluster", "--descriptors", path, "--out", out], check=True)
        t_troupe = time.perf_counter() - t
        ours = np.load(out).reshape(-1).astype(np.int64)
    t = time.perf_counter()
    ref, iters, edges, t_graph, t_iter = rcc(X)
    t_ref = time.perf_counter() - t
    print(f"{a.n} × {a.d}, {a.clusters} blobs")
    print(f"troupe cluster : {t_troupe:8.2f} s  {len(set(ours)):5d} clusters  ARI {adjusted_rand_score(truth, ours):.4f}")
    print(f"numpy/scipy RCC: {t_ref:8.2f} s  {len(set(ref)):5d} clusters  ARI {adjusted_rand_score(truth, ref):.4f}"
          f"  ({iters} iterations, {edges} edges; kNN graph {t_graph:.2f} s, iterations {t_iter:.2f} s)")
    print(f"agreement between the two: ARI {adjusted_rand_score(ref, ours):.4f}; troupe {t_ref / t_troupe:.1f}× faster")


if __name__ == "__main__":
    main()
