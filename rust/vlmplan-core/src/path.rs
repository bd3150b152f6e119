//! Paths as flat `Vec<f64>` of `dim`-sized waypoints, and their basic features.

use crate::planner::dist2;

/// Number of waypoints of a flat path.
pub fn waypoint_count(path: &[f64], dim: usize) -> usize {
    path.len() / dim
}

/// Euclidean length of a flat path.
pub fn length(path: &[f64], dim: usize) -> f64 {
    path.chunks_exact(dim).zip(path.chunks_exact(dim).skip(1)).map(|(a, b)| dist2(a, b).sqrt()).sum()
}

/// How many pieces [`densify`] cuts segment a→b into: `max(1, ceil(|b − a| / resolution))`,
/// the length summed over the coordinates in order; a float, so a huge count is a large number
/// and not an overflow.
#[inline]
fn pieces(a: &[f64], b: &[f64], resolution: f64) -> f64 {
    (dist2(a, b).sqrt() / resolution).ceil().max(1.0)
}

/// The number of waypoints [`densify`] returns, as a float (check it before densifying a path
/// from outside).
pub fn densified_len(path: &[f64], dim: usize, resolution: f64) -> f64 {
    let n = path.len() / dim;
    if n == 0 {
        return 0.0;
    }
    1.0 + (1..n).map(|w| pieces(&path[(w - 1) * dim..w * dim], &path[w * dim..(w + 1) * dim], resolution)).sum::<f64>()
}

/// Interpolates every segment so no step exceeds `resolution` (both ends kept): segment a→b
/// becomes the `n` points `a + (k / n)·(b − a)`, `k = 1..n`, `n` as [`densified_len`] counts
/// (callers with paths from outside check that count first).
/// The one rule for trails (`vlmplan.problems.densify` is this function).
pub fn densify(path: &[f64], dim: usize, resolution: f64) -> Vec<f64> {
    let mut out = Vec::new();
    let n = path.len() / dim;
    if n == 0 {
        return out;
    }
    out.extend_from_slice(&path[..dim]);
    for w in 1..n {
        let a = &path[(w - 1) * dim..w * dim];
        let b = &path[w * dim..(w + 1) * dim];
        let steps = pieces(a, b, resolution) as usize;
        for s in 1..=steps {
            let t = s as f64 / steps as f64;
            out.extend(a.iter().zip(b).map(|(x, y)| x + t * (y - x)));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn length_and_densify() {
        let p = [0.0, 0.0, 3.0, 4.0, 3.0, 5.0];
        assert!((length(&p, 2) - 6.0).abs() < 1e-12);
        let d = densify(&p, 2, 0.5);
        assert_eq!(waypoint_count(&d, 2), 1 + 10 + 2);
        assert!((length(&d, 2) - 6.0).abs() < 1e-9);
        assert_eq!(&d[d.len() - 2..], &[3.0, 5.0]);
    }
}
