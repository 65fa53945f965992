//! The two unit meshes every bone and joint instance draws: a cylinder (radius 1, z 0..1, open
//! ends hidden inside the joints) and a UV sphere (radius 1). Vertices are position + normal.

use std::f32::consts::{PI, TAU};

pub struct Mesh {
    /// x, y, z, nx, ny, nz
    pub vertices: Vec<[f32; 6]>,
    pub indices: Vec<u16>,
}

pub fn cylinder(segments: usize) -> Mesh {
    let mut vertices = Vec::new();
    let mut indices = Vec::new();
    for i in 0..=segments {
        let a = TAU * i as f32 / segments as f32;
        let (x, y) = (a.cos(), a.sin());
        vertices.push([x, y, 0.0, x, y, 0.0]);
        vertices.push([x, y, 1.0, x, y, 0.0]);
    }
    for i in 0..segments as u16 {
        let (a, b, c, d) = (2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3);
        indices.extend([a, c, b, b, c, d]);
    }
    Mesh { vertices, indices }
}

pub fn sphere(rings: usize, segments: usize) -> Mesh {
    let mut vertices = Vec::new();
    let mut indices = Vec::new();
    for r in 0..=rings {
        let theta = PI * r as f32 / rings as f32;
        for s in 0..=segments {
            let phi = TAU * s as f32 / segments as f32;
            let p = [theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos()];
            vertices.push([p[0], p[1], p[2], p[0], p[1], p[2]]);
        }
    }
    let row = segments as u16 + 1;
    for r in 0..rings as u16 {
        for s in 0..segments as u16 {
            let (a, b) = (r * row + s, (r + 1) * row + s);
            indices.extend([a, b, a + 1, a + 1, b, b + 1]);
        }
    }
    Mesh { vertices, indices }
}

#[cfg(test)]
mod tests {
    #[test]
    fn triangles_face_outwards() {
        for m in [super::cylinder(10), super::sphere(6, 10)] {
            for t in m.indices.chunks(3) {
                let v: Vec<glam::Vec3> =
                    t.iter().map(|&i| glam::Vec3::from_slice(&m.vertices[i as usize][..3])).collect();
                let n = (v[1] - v[0]).cross(v[2] - v[0]);
                if n.length() < 1e-6 {
                    continue; // the sphere's poles
                }
                let centre = (v[0] + v[1] + v[2]) / 3.0;
                let outward = glam::Vec3::new(centre.x, centre.y, if m.indices.len() == 60 { 0.0 } else { centre.z });
                assert!(n.dot(outward) > 0.0, "a triangle faces inwards");
            }
        }
    }
}
