//! Grey-level image pyramids for Lucas–Kanade: a 5-tap binomial blur (1 4 6 4 1)/16 and 2× decimation
//! per level, with central-difference gradients.

/// A single-channel float image.
#[derive(Debug, Clone)]
pub struct Grey {
    pub w: usize,
    pub h: usize,
    pub px: Vec<f32>,
}

impl Grey {
    /// Luma (BT.601) of a packed RGB8 image.
    pub fn from_rgb(w: usize, h: usize, rgb: &[u8]) -> Grey {
        let px = rgb.chunks_exact(3).map(|p| 0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32).collect();
        Grey { w, h, px }
    }

    #[inline]
    pub fn at(&self, x: isize, y: isize) -> f32 {
        let x = x.clamp(0, self.w as isize - 1) as usize;
        let y = y.clamp(0, self.h as isize - 1) as usize;
        self.px[y * self.w + x]
    }

    /// Bilinear sample (clamped at the borders).
    #[inline]
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (xi, yi) = (x0 as isize, y0 as isize);
        if xi >= 0 && yi >= 0 && (xi as usize) + 1 < self.w && (yi as usize) + 1 < self.h {
            // interior: no clamping
            let i = yi as usize * self.w + xi as usize;
            let (a, b, c, d) = (self.px[i], self.px[i + 1], self.px[i + self.w], self.px[i + self.w + 1]);
            return a + (b - a) * fx + (c - a) * fy + (a - b - c + d) * fx * fy;
        }
        let a = self.at(xi, yi);
        let b = self.at(xi + 1, yi);
        let c = self.at(xi, yi + 1);
        let d = self.at(xi + 1, yi + 1);
        a + (b - a) * fx + (c - a) * fy + (a - b - c + d) * fx * fy
    }

    /// Separable blur with the 5-tap binomial kernel (borders clamped).
    pub fn blur(&self) -> Grey {
        let (w, h) = (self.w, self.h);
        let k = [1.0f32 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];
        let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
        let mut tmp = vec![0.0f32; w * h];
        for y in 0..h {
            let row = &self.px[y * w..(y + 1) * w];
            let out = &mut tmp[y * w..(y + 1) * w];
            for x in 0..w {
                out[x] = if x >= 2 && x + 2 < w {
                    k[0] * (row[x - 2] + row[x + 2]) + k[1] * (row[x - 1] + row[x + 1]) + k[2] * row[x]
                } else {
                    (0..5).map(|t| k[t] * row[clamp(x as isize + t as isize - 2, w)]).sum()
                };
            }
        }
        let mut out = vec![0.0f32; w * h];
        for y in 0..h {
            let rows: [usize; 5] = std::array::from_fn(|t| clamp(y as isize + t as isize - 2, h) * w);
            for x in 0..w {
                out[y * w + x] = k[0] * (tmp[rows[0] + x] + tmp[rows[4] + x])
                    + k[1] * (tmp[rows[1] + x] + tmp[rows[3] + x])
                    + k[2] * tmp[rows[2] + x];
            }
        }
        Grey { w, h, px: out }
    }

    /// A crop (clamped to the image).
    pub fn crop(&self, x0: usize, y0: usize, x1: usize, y1: usize) -> Grey {
        let (x1, y1) = (x1.min(self.w), y1.min(self.h));
        let (w, h) = (x1.saturating_sub(x0), y1.saturating_sub(y0));
        let mut px = Vec::with_capacity(w * h);
        for y in y0..y1 {
            px.extend_from_slice(&self.px[y * self.w + x0..y * self.w + x1]);
        }
        Grey { w, h, px }
    }

    /// Blur and keep every second pixel.
    pub fn down(&self) -> Grey {
        let b = self.blur();
        let (w, h) = (self.w.div_ceil(2), self.h.div_ceil(2));
        let mut px = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                px.push(b.px[(2 * y).min(self.h - 1) * self.w + (2 * x).min(self.w - 1)]);
            }
        }
        Grey { w, h, px }
    }
}

/// One pyramid level: the image and its x/y gradients.
#[derive(Debug, Clone)]
pub struct Level {
    pub img: Grey,
    pub gx: Grey,
    pub gy: Grey,
}

fn gradients(g: &Grey) -> (Grey, Grey) {
    let (w, h) = (g.w, g.h);
    let mut gx = vec![0.0f32; w * h];
    let mut gy = vec![0.0f32; w * h];
    for y in 0..h {
        let (up, down) = (y.saturating_sub(1) * w, (y + 1).min(h - 1) * w);
        for x in 0..w {
            let (l, r) = (x.saturating_sub(1), (x + 1).min(w - 1));
            gx[y * w + x] = 0.5 * (g.px[y * w + r] - g.px[y * w + l]);
            gy[y * w + x] = 0.5 * (g.px[down + x] - g.px[up + x]);
        }
    }
    (Grey { w, h, px: gx }, Grey { w, h, px: gy })
}

/// Level 0 is the (lightly smoothed) image; each next level is half the size.
pub fn pyramid(g: &Grey, levels: usize) -> Vec<Level> {
    let mut out = Vec::with_capacity(levels);
    let mut cur = g.blur();
    for l in 0..levels {
        let (gx, gy) = gradients(&cur);
        let next = (l + 1 < levels).then(|| cur.down());
        out.push(Level { img: cur, gx, gy });
        match next {
            Some(n) if n.w >= 8 && n.h >= 8 => cur = n,
            _ => break,
        }
    }
    out
}
