use troupe::detect::check::consistent_people;
fn main() {
    let root = std::path::Path::new("../shared/datasets/pose2sim_demo_multiperson");
    let mut scene = troupe::ingest::open_scene(root).unwrap();
    troupe::ingest::attach_pose_folders(&mut scene, std::path::Path::new("/tmp/p2s/pose")).unwrap();
    for f in 0..100 {
        let dets: Vec<&[troupe::scene::Detection]> = scene.poses.iter().map(|t| t.at(f)).collect();
        let people = consistent_people(&scene.cameras, &dets, f, 0.3, 1000.0);
        if people.len() < 2 || people[1].median_px > 25.0 {
            println!("frame {f}: counts {:?} best {:?}", dets.iter().map(|d| d.len()).collect::<Vec<_>>(),
                people.iter().take(3).map(|p| (p.detections.clone(), p.median_px as i32, p.joints)).collect::<Vec<_>>());
        }
    }
}
