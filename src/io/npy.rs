//! NumPy `.npy` (format 1.0) for float32 matrices, so descriptors and embeddings open in numpy.

use super::error::{FormatError, Result};
use std::path::Path;

/// A row-major float32 matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct Matrix {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f32>,
}

impl Matrix {
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }
}

/// The bytes of a `.npy` file holding `m` (`<f4`, C order).
pub fn npy_bytes(m: &Matrix) -> Vec<u8> {
    let mut out = npy_header("<f4", m.rows, m.cols, m.data.len() * 4);
    for v in &m.data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// The bytes of a `.npy` file holding a row-major `rows × cols` float64 matrix (for exchanges
/// that must not round, e.g. a solver's problem handed to a reference implementation).
pub fn npy_f64_bytes(rows: usize, cols: usize, data: &[f64]) -> Vec<u8> {
    assert_eq!(rows * cols, data.len(), "shape fits the data");
    let mut out = npy_header("<f8", rows, cols, data.len() * 8);
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

fn npy_header(descr: &str, rows: usize, cols: usize, payload: usize) -> Vec<u8> {
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    // magic (6) + version (2) + length (2) + header + '\n', padded to a multiple of 64
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + payload);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out
}

pub fn read_npy(path: &Path) -> Result<Matrix> {
    let bytes = std::fs::read(path).map_err(|e| FormatError::io(path, e))?;
    parse_npy(path, &bytes)
}

pub fn parse_npy(path: &Path, bytes: &[u8]) -> Result<Matrix> {
    let err = |m: &str| FormatError::new(path, format!("not a float32 .npy matrix: {m}"));
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(err("no NUMPY magic"));
    }
    let (hlen, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        v => return Err(err(&format!("format version {v}"))),
    };
    let header = std::str::from_utf8(bytes.get(start..start + hlen).ok_or_else(|| err("truncated header"))?)
        .map_err(|_| err("header is not text"))?;
    if !header.contains("'descr': '<f4'") {
        return Err(err(&format!("dtype is not '<f4' ({})", header.trim())));
    }
    if header.contains("'fortran_order': True") {
        return Err(err("Fortran order"));
    }
    let shape_txt = header.split("'shape':").nth(1).and_then(|s| s.split(')').next()).ok_or_else(|| err("no shape"))?;
    let dims: Vec<usize> = shape_txt
        .trim()
        .trim_start_matches('(')
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().map_err(|_| err("bad shape")))
        .collect::<Result<_>>()?;
    let (rows, cols) = match dims.as_slice() {
        [r, c] => (*r, *c),
        [r] => (*r, 1),
        _ => return Err(err(&format!("shape {dims:?} is not 2-D"))),
    };
    let body = &bytes[start + hlen..];
    // a header's shape is checked against the bytes really there before anything is allocated
    // (and without overflow: a shape of (2^62, 1) once read as 0 bytes)
    if rows.checked_mul(cols).and_then(|n| n.checked_mul(4)) != Some(body.len()) {
        return Err(err(&format!("{} data bytes for shape ({rows}, {cols})", body.len())));
    }
    let data = body.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    Ok(Matrix { rows, cols, data })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_aligned_header() {
        let m = Matrix { rows: 3, cols: 2, data: vec![1.0, -2.5, 3.25, 0.0, 1e-3, 7.0] };
        let b = npy_bytes(&m);
        let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        assert_eq!(parse_npy(Path::new("x.npy"), &b).unwrap(), m);
        assert!(parse_npy(Path::new("x.npy"), &b[..b.len() - 4]).unwrap_err().to_string().contains("x.npy"));
    }
}
