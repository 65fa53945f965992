"""Reads the cut's exports back with independent readers and prints what they say, as JSON.

Usage: read_exports.py DIR TITLE FPS
  DIR/TITLE.otio    OpenTimelineIO's own reader
  DIR/TITLE.edl     otio-cmx3600-adapter
  DIR/TITLE.fcpxml  otio-fcpx-xml-adapter (the flattened project: it has no multicam support) and
                    an exact ElementTree walk of the multicam project (structure + rational times)
  DIR/TITLE.xml     otio-fcp-adapter (FCP 7 XML)
Cut points are reference frames from the first shot; angles are (name, first frame on the
multicam timeline). Exits 3 when a reader is not installed.
"""
import json
import sys
import xml.etree.ElementTree as ET
from fractions import Fraction

try:
    import opentimelineio as otio
    import otio_cmx3600_adapter  # noqa: F401 (the readers are plugins: present, or skip)
    import otio_fcp_adapter  # noqa: F401
    import otio_fcpx_xml_adapter  # noqa: F401
except ImportError:
    sys.exit(3)

d, title, fps = sys.argv[1], sys.argv[2], float(sys.argv[3])
out = {}


def clips_of(track):
    """(start in the track, duration, name, source start) of each clip, in frames."""
    got = []
    for item in track:
        if isinstance(item, otio.schema.Clip):
            r = track.range_of_child(item)
            got.append([round(r.start_time.to_frames()), round(r.duration.to_frames()), item.name,
                        round(item.source_range.start_time.to_frames())])
    return got


t = otio.adapters.read_from_file(f"{d}/{title}.otio")
tracks = {tr.name: tr for tr in t.tracks}
out["otio"] = {
    "cut": clips_of(tracks["cut"]),
    "angles": [[tr.name, clips_of(tr)[0][0]] for tr in t.tracks if tr.name != "cut"],
    "angle_meta": [c.metadata["troupe"]["angle"] for c in tracks["cut"] if isinstance(c, otio.schema.Clip)],
}

try:
    e = otio.adapters.read_from_file(f"{d}/{title}.edl", rate=round(fps))
    out["edl"] = {"cut": clips_of(e.tracks[0])}
except Exception as ex:  # the adapter missing
    if "No adapter" in str(ex) or "adapter" in type(ex).__name__.lower():
        sys.exit(3)
    raise

x = otio.adapters.read_from_file(f"{d}/{title}.fcpxml")
flat = [tl for tl in x if tl.name.endswith("(flattened)")][0]
lanes = {tr.name: tr for tr in flat.tracks}  # "0": the storyline; "-1": the sound below it, if any
out["fcpxml_adapter"] = {"cut": clips_of(lanes["0"]), "sound": clips_of(lanes["-1"]) if "-1" in lanes else []}

# the multicam project, exactly
root = ET.parse(f"{d}/{title}.fcpxml").getroot()
assert root.tag == "fcpxml" and root.get("version") == "1.9", root.attrib
res = root.find("resources")
ids = {r.get("id"): r for r in res}
assert len(ids) == len(list(res)), "resource ids are unique"
formats = {k: v for k, v in ids.items() if v.tag == "format"}


def seconds(v):
    assert v.endswith("s"), v
    return Fraction(v[:-1])


def frames(v, fmt):
    fd = seconds(formats[fmt].get("frameDuration"))
    q = seconds(v) / fd
    assert q.denominator == 1, f"{v} is not on a frame boundary of {fmt}"
    return int(q)


for a in (r for r in res if r.tag == "asset"):
    assert a.get("format") in formats and a.find("media-rep").get("src"), a.attrib
mc_media = [r for r in res if r.tag == "media" and r.find("multicam") is not None][0]
mc = mc_media.find("multicam")
mfmt = mc.get("format")
assert mfmt in formats
angles = []
for ang in mc.findall("mc-angle"):
    clip = ang.find("asset-clip")
    assert ids[clip.get("ref")].tag == "asset"
    at = 0
    for item in ang:  # the angle is a storyline: its items follow each other
        assert frames(item.get("offset"), mfmt) == at, "items of an angle are contiguous"
        at += frames(item.get("duration"), item.get("format", mfmt))
    angles.append([ang.get("angleID"), frames(clip.get("offset"), mfmt)])
out["fcpxml_multicam"] = {"angles": angles}
assert len({a[0] for a in angles}) == len(angles), "angle ids are unique"
proj = [p for p in root.iter("project") if not p.get("name").endswith("(flattened)")][0]
seq = proj.find("sequence")
cut, at = [], 0
for item in seq.find("spine"):
    off = frames(item.get("offset"), mfmt)
    assert off == at, "the spine is contiguous"
    dur = frames(item.get("duration"), mfmt)
    if item.tag == "mc-clip":
        assert item.get("ref") == mc_media.get("id")
        sources = item.findall("mc-source")
        assert all(x.get("angleID") in {a[0] for a in angles} for x in sources)
        picture = [x for x in sources if x.get("srcEnable") in ("all", "video")]
        assert len(picture) == 1, "one angle gives the picture"
        cut.append([off, dur, picture[0].get("angleID"), frames(item.get("start"), mfmt)])
    else:
        assert item.tag == "gap", item.tag
    at = off + dur
assert frames(seq.get("duration"), mfmt) == at
out["fcpxml_multicam"]["cut"] = cut

xm = otio.adapters.read_from_file(f"{d}/{title}.xml")
tls = list(xm) if isinstance(xm, otio.schema.SerializableCollection) else [xm]
by_name = {tl.name: tl for tl in tls}
out["xmeml"] = {
    "cut": clips_of(by_name[title].tracks[0]),
    "angles": [clips_of(tr)[0][2::-2] for tr in by_name[f"{title} angles"].tracks
               if tr.kind == otio.schema.TrackKind.Video],
}
print(json.dumps(out))
