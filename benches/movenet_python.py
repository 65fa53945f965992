#!/usr/bin/env python3
"""MoveNet MultiPose throughput with the Python onnxruntime session, for comparison with `troupe detect`.

Same work as troupe: every frame of every video decoded (FFmpeg, bilinear scale to the letterboxed
content size), padded into the model input, one session run per frame, people decoded.
Usage: benches/movenet_python.py MODEL VIDEO... [--threads N] [--input WxH]
"""
import argparse, json, subprocess, sys, time

import numpy as np
import onnxruntime as ort


def frames(video, w, h):
    """RGB frames of a video scaled to w×h by an FFmpeg child process (decoding runs beside inference)."""
    cmd = ["ffmpeg", "-v", "quiet", "-i", video, "-vf", f"scale={w}:{h}:flags=bilinear",
           "-f", "rawvideo", "-pix_fmt", "rgb24", "pipe:"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE)
    n = w * h * 3
    while True:
        buf = p.stdout.read(n)
        if len(buf) < n:
            break
        yield np.frombuffer(buf, np.uint8).reshape(h, w, 3)
    p.wait()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("model")
    ap.add_argument("videos", nargs="+")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--input", default="256x448")
    ap.add_argument("--frame", default="1088x1920", help="frame size of the videos")
    a = ap.parse_args()
    iw, ih = map(int, a.input.split("x"))
    fw, fh = map(int, a.frame.split("x"))
    s = min(iw / fw, ih / fh)
    cw, ch = min(iw, round(fw * s)), min(ih, round(fh * s))
    so = ort.SessionOptions()
    so.intra_op_num_threads = a.threads
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(a.model, so, providers=["CPUExecutionProvider"])
    inp = np.zeros((1, ih, iw, 3), np.int32)
    t0 = time.perf_counter()
    count = people = 0
    for v in a.videos:
        for f in frames(v, cw, ch):
            inp[0, :ch, :cw] = f
            out = sess.run(None, {"input": inp})[0][0]
            people += int((out[:, 55] >= 0.25).sum())
            count += 1
    dt = time.perf_counter() - t0
    print(json.dumps({"frames": count, "seconds": round(dt, 2), "fps": round(count / dt, 2), "people": people,
                      "threads": a.threads, "input": a.input}))


if __name__ == "__main__":
    sys.exit(main())
