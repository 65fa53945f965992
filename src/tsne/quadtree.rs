//! The Barnes-Hut quadtree over the 2-D embedding: far cells stand in for all their points in the
//! repulsive forces (van der Maaten 2014, §4.2): a cell of width w at distance d is summarised when
//! w / d < θ.

const LEAF: usize = 8;
const MAX_DEPTH: usize = 32;

#[derive(Debug, Clone)]
struct Node {
    /// Centre of mass and point count.
    com: [f64; 2],
    count: usize,
    /// The cell's width (its longer side).
    width: f64,
    /// First child index (4 consecutive), or 0 for a leaf.
    children: u32,
    /// A leaf's points: `order[first..first + count]`.
    first: u32,
}

pub struct QuadTree {
    nodes: Vec<Node>,
    order: Vec<u32>,
    points: Vec<[f64; 2]>,
}

impl QuadTree {
    pub fn build(points: &[[f64; 2]]) -> QuadTree {
        let mut min = [f64::INFINITY; 2];
        let mut max = [f64::NEG_INFINITY; 2];
        for p in points {
            for k in 0..2 {
                min[k] = min[k].min(p[k]);
                max[k] = max[k].max(p[k]);
            }
        }
        let mut t = QuadTree {
            nodes: Vec::with_capacity(2 * points.len() / LEAF + 8),
            order: (0..points.len() as u32).collect(),
            points: points.to_vec(),
        };
        if points.is_empty() {
            return t;
        }
        let w = (max[0] - min[0]).max(max[1] - min[1]).max(1e-12);
        t.nodes.push(Node { com: [0.0; 2], count: 0, width: w, children: 0, first: 0 });
        let n = points.len();
        t.split(0, 0, n, [min[0], min[1]], w, 0);
        t
    }

    /// Fills node `at` with the points `order[lo..hi]` in the square at `corner` of side `w`.
    fn split(&mut self, at: usize, lo: usize, hi: usize, corner: [f64; 2], w: f64, depth: usize) {
        let mut com = [0.0; 2];
        for &i in &self.order[lo..hi] {
            let p = self.points[i as usize];
            com[0] += p[0];
            com[1] += p[1];
        }
        let count = hi - lo;
        let node = &mut self.nodes[at];
        node.com = [com[0] / count as f64, com[1] / count as f64];
        node.count = count;
        node.width = w;
        node.first = lo as u32;
        if count <= LEAF || depth >= MAX_DEPTH {
            return;
        }
        let mid = [corner[0] + w / 2.0, corner[1] + w / 2.0];
        let quadrant = |p: [f64; 2]| (p[0] >= mid[0]) as usize + 2 * (p[1] >= mid[1]) as usize;
        // partition order[lo..hi] by quadrant (counting sort)
        let mut counts = [0usize; 4];
        for &i in &self.order[lo..hi] {
            counts[quadrant(self.points[i as usize])] += 1;
        }
        let mut next = [lo, lo + counts[0], lo + counts[0] + counts[1], lo + counts[0] + counts[1] + counts[2]];
        let bounds = next;
        let mut sorted = vec![0u32; count];
        for &i in &self.order[lo..hi] {
            let q = quadrant(self.points[i as usize]);
            sorted[next[q] - lo] = i;
            next[q] += 1;
        }
        self.order[lo..hi].copy_from_slice(&sorted);
        let first_child = self.nodes.len();
        self.nodes[at].children = first_child as u32;
        for _ in 0..4 {
            self.nodes.push(Node { com: [0.0; 2], count: 0, width: w / 2.0, children: 0, first: 0 });
        }
        for q in 0..4 {
            let (a, b) = (bounds[q], bounds[q] + counts[q]);
            if a < b {
                let c = [
                    corner[0] + if q & 1 == 1 { w / 2.0 } else { 0.0 },
                    corner[1] + if q & 2 == 2 { w / 2.0 } else { 0.0 },
                ];
                self.split(first_child + q, a, b, c, w / 2.0, depth + 1);
            }
        }
    }

    /// The repulsive force on point `i` (unnormalised: Σ q²·(y_i − y_j) with q = 1/(1+d²)) and its
    /// share of Z = Σ q.
    pub fn repulsion(&self, i: usize, theta: f64) -> ([f64; 2], f64) {
        let y = self.points[i];
        let mut f = [0.0; 2];
        let mut z = 0.0;
        if self.nodes.is_empty() {
            return (f, z);
        }
        let mut stack: Vec<u32> = vec![0];
        let theta2 = theta * theta;
        while let Some(at) = stack.pop() {
            let node = &self.nodes[at as usize];
            if node.count == 0 {
                continue;
            }
            let dx = y[0] - node.com[0];
            let dy = y[1] - node.com[1];
            let d2 = dx * dx + dy * dy;
            if node.children == 0 {
                let first = node.first as usize;
                for &j in &self.order[first..first + node.count] {
                    if j as usize == i {
                        continue;
                    }
                    let p = self.points[j as usize];
                    let (ex, ey) = (y[0] - p[0], y[1] - p[1]);
                    let q = 1.0 / (1.0 + ex * ex + ey * ey);
                    z += q;
                    f[0] += q * q * ex;
                    f[1] += q * q * ey;
                }
            } else if node.width * node.width < theta2 * d2 {
                let q = 1.0 / (1.0 + d2);
                let n = node.count as f64;
                z += n * q;
                f[0] += n * q * q * dx;
                f[1] += n * q * q * dy;
            } else {
                let c = node.children;
                stack.extend([c, c + 1, c + 2, c + 3]);
            }
        }
        (f, z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exact(points: &[[f64; 2]], i: usize) -> ([f64; 2], f64) {
        let mut f = [0.0; 2];
        let mut z = 0.0;
        for (j, p) in points.iter().enumerate() {
            if j == i {
                continue;
            }
            let (ex, ey) = (points[i][0] - p[0], points[i][1] - p[1]);
            let q = 1.0 / (1.0 + ex * ex + ey * ey);
            z += q;
            f[0] += q * q * ex;
            f[1] += q * q * ey;
        }
        (f, z)
    }

    #[test]
    fn theta_zero_is_exact_and_half_is_close() {
        let mut s = 7u64;
        let mut r = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64 * 20.0 - 10.0
        };
        let pts: Vec<[f64; 2]> = (0..500).map(|_| [r(), r()]).collect();
        let t = QuadTree::build(&pts);
        for i in [0, 17, 499] {
            let (fe, ze) = exact(&pts, i);
            let (f0, z0) = t.repulsion(i, 0.0);
            assert!((z0 - ze).abs() < 1e-9 * ze && (f0[0] - fe[0]).abs() < 1e-9 && (f0[1] - fe[1]).abs() < 1e-9);
            let (f, z) = t.repulsion(i, 0.5);
            assert!((z - ze).abs() < 0.02 * ze, "Z {z} vs {ze}");
            let norm = (fe[0].powi(2) + fe[1].powi(2)).sqrt();
            let err = ((f[0] - fe[0]).powi(2) + (f[1] - fe[1]).powi(2)).sqrt();
            assert!(err < 0.05 * norm + 1e-6, "force error {err} of {norm}");
        }
    }
}
