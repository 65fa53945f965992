use troupe::sync::*;
fn main() {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).unwrap());
    let a: usize = std::env::args().nth(2).unwrap().parse().unwrap();
    let b: usize = std::env::args().nth(3).unwrap().parse().unwrap();
    let scene = troupe::ingest::open_scene(&dir).unwrap();
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let tr = troupe::io::truth_csv::read_tracklets(&dir.join("troupe/tracklets.csv"), &names).unwrap();
    let per: Vec<Vec<&troupe::io::truth_csv::Tracklet>> =
        (0..names.len()).map(|c| tr.iter().filter(|t| t.camera == c).collect()).collect();
    let pts: Vec<_> =
        (0..names.len()).map(|c| troupe::geometry::undistort_track(&scene.cameras[c], &scene.poses[c], 0.3)).collect();
    let idx: Vec<Vec<Vec<usize>>> = (0..names.len())
        .map(|c| {
            let mut idx: Vec<Vec<usize>> = scene.poses[c].frames.iter().map(|d| vec![usize::MAX; d.len()]).collect();
            for (k, t) in per[c].iter().enumerate() {
                for &(f, d) in &t.members {
                    idx[f][d] = k;
                }
            }
            idx
        })
        .collect();
    let va = CameraView { camera: &scene.cameras[a], points: &pts[a], tracklet_of: &idx[a] };
    let vb = CameraView { camera: &scene.cameras[b], points: &pts[b], tracklet_of: &idx[b] };
    let ep = EvidenceParams { tau: 8.0, min_joints: 6, joint_frac: 0.75, stride: 2 };
    for w in (-60..=60).step_by(3) {
        let c = pair_evidence(&va, &vb, w, &ep);
        let m = matches(&c, 3, 0.6);
        let tot: u32 = c.values().map(|x| x.1).sum();
        println!(
            "{w:4} matches {:3} score {:5} consistent-detpairs {tot}",
            m.len(),
            m.iter().map(|x| x.2).sum::<u32>()
        );
    }
}
