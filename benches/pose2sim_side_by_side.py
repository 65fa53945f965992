#!/usr/bin/env python3
"""troupe and Pose2Sim side by side on the same inputs: a fresh random matrix of `troupe synth`
scenes (JSON detections with OpenPose-like errors, BODY_25, occluders, synchronised cameras — Pose2Sim
needs them synchronised), each run through

  * `troupe run SCENE` (every stage: tracklets, sync, association, the spatiotemporal 3D solve), and
  * Pose2Sim 0.10.49's personAssociation + triangulation (`benches/pose2sim_run.py`),

both scored by `troupe eval` against the scene's truth (Shelf/Campus protocol PCP, MPJPE), with wall
times. Prints a row per scene and the median / worst of each figure.

    python3 benches/pose2sim_side_by_side.py --scenes 8 [--seed S] --pose2sim-python VENV/bin/python

TROUPE (default `troupe` on PATH) is the binary. The per-scene seeds are printed; `--seed` repeats a
matrix. Times are wall clock on this machine, each tool run alone (not concurrently).
"""
import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def run(cmd, **kw):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, **kw)


def evaluate(troupe, scene, out):
    """(limbs PCP %, protocol PCP %, MPJPE mm) as `troupe eval` scores them. The limbs PCP is the
    mean of the protocol's eight arm and leg parts: Pose2Sim's BODY_25 output has no eyes or ears,
    so its head (and the torso, which ends at the head's bottom) cannot be scored — the limbs are
    the like-for-like comparison. MPJPE: the mean over matched people."""
    r = json.loads(run([troupe, "eval", scene, "--out", out, "--json"]).stdout)
    protocol = r.get("skeletons_protocol", {})
    pcp = protocol.get("average")
    parts = protocol.get("parts", {})
    limbs = [v for k, v in parts.items() if "arm" in k or "leg" in k]
    limbs_pcp = sum(limbs) / len(limbs) if limbs else None
    people = r.get("skeletons")
    mpjpe = 1000.0 * sum(p["mpjpe"] for p in people) / len(people) if isinstance(people, list) and people else None
    return limbs_pcp, pcp, mpjpe


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--seed", type=int, default=None, help="first seed (default: from the clock)")
    ap.add_argument("--pose2sim-python", required=True, help="a Python with pose2sim==0.10.49 installed")
    ap.add_argument("--troupe", default=os.environ.get("TROUPE", "troupe"))
    ap.add_argument("--cams", type=int, default=None, help="every scene with this many cameras (default 4–8)")
    ap.add_argument("--frames", type=int, default=None, help="every scene this long (default 150 or 300)")
    ap.add_argument("--people", default="2-8", help="actors per scene, a range LO-HI (default 2-8)")
    ap.add_argument("--keep", default=None, help="keep the scenes and both outputs under this folder")
    a = ap.parse_args()
    first = a.seed if a.seed is not None else int(time.time()) % 1_000_000
    rng = random.Random(first)
    base = a.keep or tempfile.mkdtemp(prefix="p2s_side_")
    os.makedirs(base, exist_ok=True)
    rows = []
    print(f"first seed {first}; scenes under {base}")
    print(f"{'seed':>8} {'cams':>4} {'people':>6} {'frames':>6} {'occ':>3} | {'troupe s':>8} {'limbs':>6} {'PCP':>6} "
          f"{'MPJPE':>6} | {'P2S s':>7} {'limbs':>6} {'PCP':>6} {'MPJPE':>6} | {'speed-up':>8}")
    for i in range(a.scenes):
        seed = first * 100 + i
        lo, hi = (int(v) for v in a.people.split("-"))
        cams, people = rng.randint(4, 8), rng.randint(lo, hi)
        frames, occ = rng.choice([150, 300]), rng.randint(0, 2)
        cams, frames = a.cams or cams, a.frames or frames
        scene = os.path.join(base, f"scene_{seed}")
        run([a.troupe, "synth", scene, "--force", "--seed", str(seed), "--people", str(people), "--bystanders", "1",
             "--cams", str(cams), "--frames", str(frames), "--occluders", str(occ), "--layout", "body25"])
        t0 = time.perf_counter()
        run([a.troupe, "run", scene])
        troupe_s = time.perf_counter() - t0
        t_limbs, t_pcp, t_mm = evaluate(a.troupe, scene, os.path.join(scene, "troupe"))
        work = os.path.join(base, f"pose2sim_{seed}")
        t0 = time.perf_counter()
        p = run([a.pose2sim_python, os.path.join(HERE, "pose2sim_run.py"), scene, work])
        p2s_wall = time.perf_counter() - t0
        info = json.loads(p.stdout.strip().splitlines()[-1])
        p2s_s = info["association_s"] + info["triangulation_s"]
        p_limbs, p_pcp, p_mm = evaluate(a.troupe, scene, os.path.dirname(info["skeletons_csv"]))
        fmt = lambda v, w=6: f"{v:>{w}.1f}" if v is not None else f"{'-':>{w}}"
        print(f"{seed:>8} {cams:>4} {people:>6} {frames:>6} {occ:>3} | {troupe_s:>8.2f} {fmt(t_limbs)} {fmt(t_pcp)} "
              f"{fmt(t_mm)} | {p2s_s:>7.2f} {fmt(p_limbs)} {fmt(p_pcp)} {fmt(p_mm)} | {p2s_s / troupe_s:>7.1f}×", flush=True)
        rows.append(dict(seed=seed, troupe_s=troupe_s, troupe_limbs=t_limbs, troupe_pcp=t_pcp, troupe_mm=t_mm,
                         p2s_s=p2s_s, p2s_wall=p2s_wall, p2s_limbs=p_limbs, p2s_pcp=p_pcp, p2s_mm=p_mm,
                         speedup=p2s_s / troupe_s))

    def stat(key, higher_is_better):
        v = sorted(r[key] for r in rows if r[key] is not None)
        if not v:
            return "-", "-"
        mid = v[len(v) // 2] if len(v) % 2 else (v[len(v) // 2 - 1] + v[len(v) // 2]) / 2
        worst = v[0] if higher_is_better else v[-1]
        return f"{mid:.2f}", f"{worst:.2f}"

    print(f"\n{len(rows)} scenes (first seed {first}):      median    worst")
    for name, key, hib in [
        ("troupe run, whole (s)", "troupe_s", False),
        ("Pose2Sim assoc.+triang. (s)", "p2s_s", False),
        ("speed-up (Pose2Sim / troupe)", "speedup", True),
        ("troupe limbs PCP (%)", "troupe_limbs", True),
        ("Pose2Sim limbs PCP (%)", "p2s_limbs", True),
        ("troupe protocol PCP (%)", "troupe_pcp", True),
        ("Pose2Sim protocol PCP (%)*", "p2s_pcp", True),
        ("troupe MPJPE (mm)", "troupe_mm", False),
        ("Pose2Sim MPJPE (mm)", "p2s_mm", False),
    ]:
        m, w = stat(key, hib)
        print(f"{name:<30} {m:>8} {w:>8}")
    print("* head and torso unscorable: Pose2Sim's BODY_25 writes no eyes or ears (the limbs PCP compares like with like)")


if __name__ == "__main__":
    sys.exit(main())
