//! Colours that tell people apart: hues spread by the golden ratio, so neighbouring ids differ most.

use egui::Color32;

pub const UNASSIGNED: Color32 = Color32::from_gray(150);

pub fn person_colour(id: i64) -> Color32 {
    if id < 0 {
        return UNASSIGNED;
    }
    let h = (id as f32 * 0.618_034).fract();
    let v = if id % 2 == 0 { 0.95 } else { 0.8 };
    egui::ecolor::Hsva::new(h, 0.75, v, 1.0).into()
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_first_people_get_distinct_colours() {
        let c: Vec<_> = (0..20).map(super::person_colour).collect();
        for i in 0..c.len() {
            for j in 0..i {
                let d: i32 = (0..3).map(|k| (c[i].to_array()[k] as i32 - c[j].to_array()[k] as i32).abs()).sum();
                assert!(d > 12, "persons {i} and {j} look alike");
            }
        }
    }
}
