#!/usr/bin/env python3
"""Runs Pose2Sim's person association and triangulation on a troupe scene (the Pose2Sim layout:
calibration/*.toml, pose/<cam>_json/) as a Pose2Sim user would, and converts its TRC files into a
`skeletons3d.csv` that `troupe eval --out` scores like troupe's own.

    python pose2sim_run.py SCENE WORKDIR [--model BODY_25]

Needs `pip install pose2sim==0.10.49` in the Python that runs it. Prints one JSON line:
{"association_s": …, "triangulation_s": …, "people": …, "skeletons_csv": …}.

The configuration is Pose2Sim's own Demo_MultiPerson Config.toml with only what a headless,
already-synchronised comparison needs changed: no GUI or plots, the scene's frame rate, every frame
(`frame_range = 'all'`), the pose model of the scene, and no filtering step (troupe's figures are
unfiltered too). Everything else — thresholds, interpolation of gaps up to 20 frames — is Pose2Sim's
default.
"""
import argparse
import glob
import json
import os
import shutil
import sys
import time

import rtoml


def read_trc(path):
    """(marker names, {frame: [(x, y, z) | None per marker]}) in Pose2Sim's Y-up TRC axes."""
    with open(path) as f:
        lines = f.read().splitlines()
    names = [n for n in lines[3].split("\t")[2:] if n]
    frames = {}
    for line in lines[5:]:
        cells = line.split("\t")
        if len(cells) < 2 or not cells[0].strip():
            continue
        frame = int(float(cells[0]))
        values = cells[2:]
        joints = []
        for m in range(len(names)):
            try:
                x, y, z = (float(v) for v in values[3 * m : 3 * m + 3])
                joints.append(None if any(v != v for v in (x, y, z)) or (x, y, z) == (0.0, 0.0, 0.0) else (x, y, z))
            except (ValueError, IndexError):
                joints.append(None)
        frames[frame] = joints
    return names, frames


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("work")
    ap.add_argument("--model", default="BODY_25")
    ap.add_argument("--fps", type=float, default=30.0)
    a = ap.parse_args()

    from Pose2Sim import Pose2Sim  # noqa: imported here so that --help works without it

    demo = os.path.join(os.path.dirname(Pose2Sim.__file__), "Demo_MultiPerson", "Config.toml")
    config = rtoml.load(open(demo))
    project = os.path.abspath(a.work)
    if os.path.exists(project):
        shutil.rmtree(project)
    os.makedirs(project)
    shutil.copytree(os.path.join(a.scene, "calibration"), os.path.join(project, "calibration"))
    shutil.copytree(os.path.join(a.scene, "pose"), os.path.join(project, "pose"))
    config["project"].update(
        project_dir=project, multi_person=True, frame_rate=int(round(a.fps)), frame_range="all"
    )
    config["pose"].update(pose_model=a.model, display_detection=False, save_video="none")
    config["synchronization"].update(synchronization_gui=False, display_sync_plots=False, save_sync_plots=False)
    config["triangulation"].update(make_c3d=False, show_interp_indices=False)
    config["filtering"].update(display_figures=False, save_filt_plots=False, make_c3d=False)
    rtoml.dump(config, open(os.path.join(project, "Config.toml"), "w"))

    here = os.getcwd()
    os.chdir(project)
    try:
        # a Qualisys calibration (the Pose2Sim demo's) is converted by Pose2Sim itself first (not timed)
        if not glob.glob(os.path.join(project, "calibration", "*.toml")):
            qca = glob.glob(os.path.join(project, "calibration", "*.qca.txt"))
            if not qca:
                sys.exit(f"{a.scene}/calibration: no Pose2Sim .toml and no Qualisys .qca.txt to convert")
            config["calibration"]["calibration_type"] = "convert"
            config["calibration"]["convert"]["convert_from"] = "qualisys"
            Pose2Sim.calibration(config)
        t0 = time.perf_counter()
        Pose2Sim.personAssociation(config)
        t1 = time.perf_counter()
        Pose2Sim.triangulation(config)
        t2 = time.perf_counter()
    finally:
        os.chdir(here)

    trcs = sorted(glob.glob(os.path.join(project, "pose-3d", "*.trc")))
    out = os.path.join(project, "eval")
    os.makedirs(out)
    rows = ["person,frame,joint,x,y,z"]
    for person, path in enumerate(trcs):
        names, frames = read_trc(path)
        for frame, joints in sorted(frames.items()):
            for name, p in zip(names, joints):
                if p is None:
                    continue
                # Pose2Sim writes Y-up (its zup2yup: X←Y, Y←Z, Z←X); back to the calibration's Z-up
                x, y, z = p[2], p[0], p[1]
                rows.append(f"{person},{frame},{name},{x:.5f},{y:.5f},{z:.5f}")
    csv = os.path.join(out, "skeletons3d.csv")
    with open(csv, "w") as f:
        f.write("\n".join(rows) + "\n")
    print(json.dumps({"association_s": t1 - t0, "triangulation_s": t2 - t1, "people": len(trcs), "skeletons_csv": csv}))


if __name__ == "__main__":
    sys.exit(main())
