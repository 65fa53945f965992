#!/usr/bin/env python3
"""Troupe's per-frame stages on a Ray cluster: one Ray task per chunk, each running the troupe
binary on its chunk (`troupe run SCENE --stages tracklets,describe --cameras C --frames A..B
--out CHUNK`), then `troupe merge` of the chunks — the artifacts one `troupe run` writes, from
which `troupe run SCENE --out OUT` continues with the global stages on this machine.

A thin layer: `troupe plan --json` makes the chunks, Ray schedules them (its retries cover a
worker that dies), troupe computes and merges. Requirement: every node reaches the scene, the
models, the troupe binary and the chunk folder at the same paths — a shared filesystem (NFS, a
cluster's parallel filesystem, or one machine).

    scripts/troupe_ray.py SCENE --shards DIR --out OUT [--address ADDR] [--chunks N]
                          [--cpus-per-chunk C] [-- further troupe run flags, e.g. --reid-model M]

`--local-cluster N` starts a cluster on this machine (a head with no CPUs and N worker nodes of C
CPUs each; Ray's own `cluster_utils`), for tests and trying it out. Exit status: 0 when every
chunk and the merge succeeded; 1 with each failed chunk's error otherwise (nothing is merged).
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import time


def parse():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", help="the scene folder (on the shared filesystem)")
    ap.add_argument("--shards", required=True, help="where the chunk folders go (shared)")
    ap.add_argument("--out", required=True, help="the merged output folder")
    ap.add_argument("--address", help="the Ray cluster (default: RAY_ADDRESS, else 'auto')")
    ap.add_argument("--local-cluster", type=int, metavar="N", help="start a local cluster of N worker nodes")
    ap.add_argument("--chunks", type=int, help="at least this many chunks (default: windows of --chunk-frames)")
    ap.add_argument("--chunk-frames", type=int, default=1800, help="frames per chunk (default 1800)")
    ap.add_argument("--cpus-per-chunk", type=int, default=1, help="CPUs a chunk asks Ray for (default 1)")
    ap.add_argument("--retries", type=int, default=2, help="Ray's retries of a chunk whose worker died (default 2)")
    ap.add_argument("--troupe", default=shutil.which("troupe"), help="the troupe binary (default: on PATH)")
    ap.add_argument("--report", help="write each chunk's time and node, and the merge's, as JSON here")
    argv = sys.argv[1:]
    # after `--`: flags for every chunk's `troupe run`
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    a = ap.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    a.extra = extra
    if not a.troupe:
        ap.error("no troupe binary on PATH: give --troupe PATH")
    return a


def plan(a):
    cmd = [a.troupe, "plan", a.scene, "--shards", a.shards, "--out", a.out, "--json",
           "--cpus-per-chunk", str(a.cpus_per_chunk), "--troupe", os.path.abspath(a.troupe)]
    cmd += ["--chunks", str(a.chunks)] if a.chunks else ["--chunk-frames", str(a.chunk_frames)]
    cmd += ["--"] + a.extra
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"troupe plan failed: {p.stderr.strip()}")
    return json.loads(p.stdout)


def main():
    a = parse()
    the_plan = plan(a)
    chunks = the_plan["chunks"]
    import ray  # (after the plan: a wrong scene fails before a cluster starts)

    cluster = None
    if a.local_cluster:
        from ray.cluster_utils import Cluster

        cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
        for _ in range(a.local_cluster):
            cluster.add_node(num_cpus=a.cpus_per_chunk)
        ray.init(address=cluster.address, log_to_driver=False)
    else:
        ray.init(address=a.address or os.environ.get("RAY_ADDRESS") or "auto", log_to_driver=False)

    @ray.remote(num_cpus=a.cpus_per_chunk, max_retries=a.retries)
    def run_chunk(troupe, args, cpus):
        env = dict(os.environ, RAYON_NUM_THREADS=str(cpus))
        t0 = time.time()
        p = subprocess.run([troupe] + args, capture_output=True, text=True, env=env)
        return {
            "rc": p.returncode,
            "seconds": time.time() - t0,
            "node": ray.get_runtime_context().get_node_id()[:12],
            "stdout": p.stdout.strip()[-500:],
            "stderr": p.stderr.strip()[-2000:],
        }

    t0 = time.time()
    pending = {run_chunk.remote(the_plan["troupe"], c["args"], a.cpus_per_chunk): c for c in chunks}
    done, failed = [], []
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                c = pending.pop(ref)
                r = ray.get(ref)
                r["id"] = c["id"]
                (done if r["rc"] == 0 else failed).append(r)
                verdict = "done" if r["rc"] == 0 else f"FAILED (exit {r['rc']})"
                print(f"[{len(done) + len(failed)}/{len(chunks)}] {c['id']}: {verdict} in {r['seconds']:.1f} s on node {r['node']}",
                      flush=True)
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        sys.exit("cancelled: the chunks that finished are kept; run again to compute the rest")
    wall = time.time() - t0
    nodes = sorted({r["node"] for r in done + failed})
    ray.shutdown()
    if cluster:
        cluster.shutdown()

    report = {"chunks": done + failed, "wall_seconds": wall, "nodes": nodes}
    if failed:
        for r in failed:
            print(f"chunk {r['id']} failed: {r['stderr'] or r['stdout']}", file=sys.stderr)
        print(f"{len(failed)} of {len(chunks)} chunks failed: nothing merged", file=sys.stderr)
        write_report(a, report)
        sys.exit(1)
    print(f"{len(chunks)} chunks in {wall:.1f} s on {len(nodes)} nodes "
          f"(the chunks' times add up to {sum(r['seconds'] for r in done):.1f} s)", flush=True)
    t1 = time.time()
    m = subprocess.run([a.troupe] + the_plan["merge"]["args"], capture_output=True, text=True)
    report["merge_seconds"] = time.time() - t1
    write_report(a, report)
    if m.returncode != 0:
        sys.exit(f"troupe merge failed: {m.stderr.strip()}")
    print(m.stdout.strip())


def write_report(a, report):
    if a.report:
        with open(a.report + ".tmp", "w") as f:
            json.dump(report, f, indent=1)
        os.replace(a.report + ".tmp", a.report)


if __name__ == "__main__":
    main()
