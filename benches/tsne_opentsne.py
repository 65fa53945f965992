#!/usr/bin/env python3
"""troupe tsne vs openTSNE on the same points and threads (figures for BENCHMARKS.md).

    pip install openTSNE==1.0.4
    python3 benches/tsne_opentsne.py [--n 20000] [--d 256] [--threads 2]

Makes N points in D dimensions (20 Gaussian clusters, σ = 1, centres ~10σ apart; numpy, seeded),
runs `troupe tsne` and openTSNE (Barnes-Hut, θ = 0.5, perplexity 30, PCA initialisation, 250
early-exaggeration + 500 iterations — openTSNE's defaults, which troupe follows) and prints the time,
the final KL divergence and the 10-NN preservation of the clusters for each."""
import argparse, os, subprocess, sys, tempfile, time
import numpy as np


def knn_same_cluster(y, labels, k=10, sample=2000, seed=0):
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(y), size=min(sample, len(y)), replace=False)
    same = 0
    for i in idx:
        d = ((y - y[i]) ** 2).sum(1)
        d[i] = np.inf
        nn = np.argpartition(d, k)[:k]
        same += (labels[nn] == labels[i]).sum()
    return same / (k * len(idx))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--d", type=int, default=256)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--troupe", default=os.environ.get("TROUPE_BIN", "troupe"))
    a = ap.parse_args()
    rng = np.random.default_rng(7)
    k = 20
    centres = rng.normal(size=(k, a.d)) * 10 / np.sqrt(2)
    labels = rng.integers(0, k, size=a.n)
    x = (centres[labels] + rng.normal(size=(a.n, a.d))).astype(np.float32)
    with tempfile.TemporaryDirectory() as tmp:
        xp, yp = os.path.join(tmp, "x.npy"), os.path.join(tmp, "y.npy")
        np.save(xp, x)
        env = dict(os.environ, RAYON_NUM_THREADS=str(a.threads))
        t = time.time()
        out = subprocess.run([a.troupe, "tsne", "--descriptors", xp, "--out", yp], env=env, check=True,
                             capture_output=True, text=True).stdout
        troupe_s = time.time() - t
        kl = float(out.split("KL divergence")[1].split()[0])
        y = np.load(yp)
        print(f"troupe tsne  {a.n}×{a.d}  {a.threads} threads  {troupe_s:7.1f} s  KL {kl:.4f}  "
              f"10-NN same cluster {knn_same_cluster(y, labels):.4f}")
    from openTSNE import TSNE
    t = time.time()
    emb = TSNE(perplexity=30, theta=0.5, negative_gradient_method="bh", n_jobs=a.threads,
               random_state=1, verbose=False).fit(x)
    s = time.time() - t
    print(f"openTSNE     {a.n}×{a.d}  {a.threads} threads  {s:7.1f} s  KL {emb.kl_divergence:.4f}  "
          f"10-NN same cluster {knn_same_cluster(np.asarray(emb), labels):.4f}")
    print(f"ratio troupe / openTSNE time: {troupe_s / s:.2f}")


if __name__ == "__main__":
    sys.exit(main())
