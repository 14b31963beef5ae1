//! The conformance metric of `reference/README.md`: 8-bit RGB differences (exact: max
//! ≤ 2; match: mean ≤ 0.5 and ≤ 0.5% of pixels over 2) and float RGBA differences
//! (float match: mean ≤ 1e-3, max ≤ 2e-2).

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Exact,
    Match,
    Miss,
}

impl Level {
    pub fn name(self) -> &'static str {
        match self {
            Level::Exact => "exact",
            Level::Match => "match",
            Level::Miss => "miss",
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub struct Rgb8Diff {
    pub mean: f64,
    pub max: u8,
    pub frac_over_2: f64,
    pub level: Level,
}

/// Compares two RGBA8 images of the same size on RGB.
pub fn compare_rgb8(a: &[u8], b: &[u8]) -> Option<Rgb8Diff> {
    if a.len() != b.len() || !a.len().is_multiple_of(4) || a.is_empty() {
        return None;
    }
    let (mut sum, mut max, mut over) = (0u64, 0u8, 0usize);
    for (p, q) in a.chunks_exact(4).zip(b.chunks_exact(4)) {
        let d = (0..3).map(|c| p[c].abs_diff(q[c])).max().unwrap_or(0);
        sum += (0..3).map(|c| p[c].abs_diff(q[c]) as u64).sum::<u64>();
        max = max.max(d);
        over += (d > 2) as usize;
    }
    let n = a.len() / 4;
    let mean = sum as f64 / (3 * n) as f64;
    let frac = over as f64 / n as f64;
    let level = if max <= 2 {
        Level::Exact
    } else if mean <= 0.5 && frac <= 0.005 {
        Level::Match
    } else {
        Level::Miss
    };
    Some(Rgb8Diff { mean, max, frac_over_2: frac, level })
}

#[derive(Clone, Copy, Debug)]
pub struct FloatDiff {
    pub mean: f64,
    pub max: f64,
    pub matches: bool,
}

/// Compares two float RGBA images over all four channels.
pub fn compare_float(a: &[[f32; 4]], b: &[[f32; 4]]) -> Option<FloatDiff> {
    if a.len() != b.len() || a.is_empty() {
        return None;
    }
    let (mut sum, mut max) = (0f64, 0f64);
    for (p, q) in a.iter().zip(b) {
        for c in 0..4 {
            let d = (p[c] as f64 - q[c] as f64).abs();
            sum += d;
            max = max.max(d);
        }
    }
    let mean = sum / (4 * a.len()) as f64;
    Some(FloatDiff { mean, max, matches: mean <= 1e-3 && max <= 2e-2 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_follow_the_reference_metric() {
        let a = vec![10u8, 10, 10, 255, 20, 20, 20, 255];
        let mut b = a.clone();
        b[0] = 12;
        assert_eq!(compare_rgb8(&a, &b).unwrap().level, Level::Exact);
        b[0] = 13;
        let d = compare_rgb8(&a, &b).unwrap();
        assert_eq!((d.max, d.level), (3, Level::Miss));
        assert!((d.frac_over_2 - 0.5).abs() < 1e-12);
    }
}
