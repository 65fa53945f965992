//! Matching camera names across calibration, footage and pose folders: exact, then ignoring case and
//! punctuation (`cam_01` = `Cam01`), then by trailing number (`Camera1` = `C1` = `cam01`) when that is
//! one-to-one.

/// Lowercase alphanumerics only.
fn loose(s: &str) -> String {
    s.chars().filter(|c| c.is_ascii_alphanumeric()).collect::<String>().to_ascii_lowercase()
}

/// The number a name ends with (`cam03` → 3).
fn trailing_number(s: &str) -> Option<u64> {
    let digits: String = s.chars().rev().take_while(|c| c.is_ascii_digit()).collect();
    if digits.is_empty() {
        return None;
    }
    digits.chars().rev().collect::<String>().parse().ok()
}

/// For each name in `wanted`, the index of its match in `available` (or `None`).
/// Each stage of matching only applies where it is unambiguous.
pub fn match_names(wanted: &[String], available: &[String]) -> Vec<Option<usize>> {
    let mut out: Vec<Option<usize>> = wanted.iter().map(|w| available.iter().position(|a| a == w)).collect();
    let taken = |out: &[Option<usize>], j: usize| out.contains(&Some(j));
    type Key = dyn Fn(&str) -> Option<String>;
    let keys: [Box<Key>; 2] = [Box::new(|s| Some(loose(s))), Box::new(|s| trailing_number(s).map(|n| n.to_string()))];
    for key in keys.iter() {
        for i in 0..wanted.len() {
            if out[i].is_some() {
                continue;
            }
            let Some(k) = key(&wanted[i]) else { continue };
            let cands: Vec<usize> = (0..available.len())
                .filter(|&j| !taken(&out, j) && key(&available[j]).as_deref() == Some(&k))
                .collect();
            let rivals = wanted
                .iter()
                .enumerate()
                .filter(|(i2, w)| *i2 != i && out[*i2].is_none() && key(w).as_deref() == Some(&k))
                .count();
            if cands.len() == 1 && rivals == 0 {
                out[i] = Some(cands[0]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn exact_loose_and_numbered() {
        let m = match_names(&s(&["cam01", "cam_02", "C3", "x"]), &s(&["Camera3", "Cam02", "cam01"]));
        assert_eq!(m, vec![Some(2), Some(1), Some(0), None]);
    }

    #[test]
    fn ambiguous_numbers_do_not_match() {
        let m = match_names(&s(&["a1", "b1"]), &s(&["cam1"]));
        assert_eq!(m, vec![None, None]);
    }
}
