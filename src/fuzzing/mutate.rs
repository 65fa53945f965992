//! A seeded byte mutator for the stable-toolchain fuzz run (libFuzzer does its own, coverage-guided,
//! in `fuzz/`). Without coverage feedback the mutations lean on what breaks parsers of text formats:
//! numbers swapped for hostile ones (huge, negative, NaN, 1e309), structure tokens inserted or
//! deleted, lines duplicated or dropped, truncation, and splices of two seeds.

/// xorshift64*: small, fast, and the same sequence for a seed on every machine.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in `0..n` (`n` > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }
    pub fn chance(&mut self, p: f64) -> bool {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 <= p
    }
}

/// Values that have broken parsers: sizes that overflow, non-finite and out-of-range numbers,
/// empty and deeply nested structures, control and multi-byte characters.
const HOSTILE: &[&str] = &[
    "0",
    "-1",
    "-0",
    "1e309",
    "-1e309",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e-320",
    "4294967296",
    "18446744073709551616",
    "1000000000000",
    "9223372036854775807",
    "-9223372036854775808",
    "99999999999999999999999999999",
    "0.0000000000000000000000001",
    "null",
    "true",
    "\"\"",
    "[]",
    "{}",
    "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[",
    "{\"a\":{\"a\":{\"a\":{\"a\":{\"a\":{}}}}}}",
    "\u{0}",
    "\u{feff}",
    "é",
    "😀",
    "\r\n",
    ",",
    ",,,,",
    "\"",
    "'",
    "=",
    "<",
    ">",
    "</",
    "<!--",
    "&amp;",
    "&#0;",
    "]]>",
    "(",
    ")",
    "(1000000000000, 1000000000000)",
    "(0,)",
    "(18446744073709551615, 2)",
];

/// One mutated input from `seed` (and, for splices, `other`); `max_len` bounds its size.
pub fn mutate(rng: &mut Rng, seed: &[u8], other: &[u8], max_len: usize) -> Vec<u8> {
    let mut out = seed.to_vec();
    let rounds = 1 + rng.below(4);
    for _ in 0..rounds {
        match rng.below(11) {
            0 => flip_bit(rng, &mut out),
            1 => set_byte(rng, &mut out),
            2 => insert_token(rng, &mut out),
            3 | 4 => replace_number(rng, &mut out),
            5 => delete_range(rng, &mut out),
            6 => duplicate_range(rng, &mut out),
            7 => splice(rng, &mut out, other),
            8 => truncate(rng, &mut out),
            9 => swap_lines(rng, &mut out),
            _ => replace_token(rng, &mut out),
        }
    }
    out.truncate(max_len);
    out
}

fn flip_bit(rng: &mut Rng, b: &mut [u8]) {
    if !b.is_empty() {
        let i = rng.below(b.len());
        b[i] ^= 1 << rng.below(8);
    }
}

fn set_byte(rng: &mut Rng, b: &mut [u8]) {
    const BYTES: &[u8] = b"\0\x01\x7f\x80\xff\"{}[],:;.-+eE0123456789 \n\t<>/='#";
    if !b.is_empty() {
        let i = rng.below(b.len());
        b[i] = if rng.chance(0.5) { BYTES[rng.below(BYTES.len())] } else { rng.next_u64() as u8 };
    }
}

fn insert_token(rng: &mut Rng, b: &mut Vec<u8>) {
    let at = rng.below(b.len() + 1);
    let t = HOSTILE[rng.below(HOSTILE.len())].as_bytes();
    b.splice(at..at, t.iter().copied());
}

/// The byte ranges of the numbers in a text (digits with an optional sign, point and exponent).
fn numbers(b: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() || (b[i] == b'-' && b.get(i + 1).is_some_and(u8::is_ascii_digit)) {
            let start = i;
            i += 1;
            while i < b.len() && (b[i].is_ascii_digit() || matches!(b[i], b'.' | b'e' | b'E' | b'+' | b'-')) {
                i += 1;
            }
            spans.push((start, i));
        } else {
            i += 1;
        }
    }
    spans
}

fn replace_number(rng: &mut Rng, b: &mut Vec<u8>) {
    let spans = numbers(b);
    if spans.is_empty() {
        return insert_token(rng, b);
    }
    let (s, e) = spans[rng.below(spans.len())];
    let t: Vec<u8> = match rng.below(4) {
        0 => HOSTILE[rng.below(16)].as_bytes().to_vec(),
        1 => format!("{}", rng.next_u64() as i64).into_bytes(),
        2 => format!("{:e}", f64::from_bits(rng.next_u64())).into_bytes(),
        _ => format!("{}", rng.below(100)).into_bytes(),
    };
    b.splice(s..e, t);
}

fn delete_range(rng: &mut Rng, b: &mut Vec<u8>) {
    if b.is_empty() {
        return;
    }
    let s = rng.below(b.len());
    let longest = if rng.chance(0.8) { 8 } else { 4096 };
    let n = 1 + rng.below((b.len() - s).min(longest));
    b.drain(s..s + n);
}

fn duplicate_range(rng: &mut Rng, b: &mut Vec<u8>) {
    if b.is_empty() {
        return;
    }
    let s = rng.below(b.len());
    let n = 1 + rng.below((b.len() - s).min(256));
    let piece = b[s..s + n].to_vec();
    let times = if rng.chance(0.1) { 1 + rng.below(64) } else { 1 };
    let at = rng.below(b.len() + 1);
    b.splice(at..at, piece.repeat(times));
}

fn splice(rng: &mut Rng, b: &mut Vec<u8>, other: &[u8]) {
    if other.is_empty() || b.is_empty() {
        return;
    }
    let cut = rng.below(b.len());
    let from = rng.below(other.len());
    b.truncate(cut);
    b.extend_from_slice(&other[from..]);
}

fn truncate(rng: &mut Rng, b: &mut Vec<u8>) {
    if !b.is_empty() {
        let n = rng.below(b.len());
        b.truncate(n);
    }
}

fn swap_lines(rng: &mut Rng, b: &mut Vec<u8>) {
    let mut lines: Vec<Vec<u8>> = b.split(|c| *c == b'\n').map(<[u8]>::to_vec).collect();
    if lines.len() < 2 {
        return delete_range(rng, b);
    }
    let (i, j) = (rng.below(lines.len()), rng.below(lines.len()));
    match rng.below(3) {
        0 => lines.swap(i, j),
        1 => {
            lines.remove(i);
        }
        _ => {
            let l = lines[i].clone();
            lines.insert(j, l);
        }
    }
    *b = lines.join(&b'\n');
}

/// Replaces one structural character with another of its kind (a quote, bracket or separator).
fn replace_token(rng: &mut Rng, b: &mut [u8]) {
    const STRUCT: &[u8] = b"\"{}[],:<>=/";
    let at: Vec<usize> = b.iter().enumerate().filter(|(_, c)| STRUCT.contains(c)).map(|(i, _)| i).collect();
    if at.is_empty() {
        return set_byte(rng, b);
    }
    let i = at[rng.below(at.len())];
    b[i] = STRUCT[rng.below(STRUCT.len())];
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_inputs_and_they_differ_from_the_seed() {
        let seed = br#"{"people": [{"pose_keypoints_2d": [1.5, 2, 0.9]}]}"#;
        let run = |s| {
            let mut r = Rng::new(s);
            (0..50).map(|_| mutate(&mut r, seed, b"other", 1 << 16)).collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
        assert!(run(7).iter().filter(|m| m.as_slice() != seed).count() >= 45);
        assert_eq!(numbers(b"a -1.5e3, 7"), vec![(2, 8), (10, 11)]);
    }
}
