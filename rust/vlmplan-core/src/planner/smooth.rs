//! Seeded shortcut smoothing: pick two random points along the path (uniform by arc length);
//! if the straight motion between them is free and costs less than the stretch of path it would
//! replace, replace that stretch by it. The end points never move. With the path length as cost
//! (BiRRT) every free shortcut is taken; with a PRM's shaped cost the shortcuts remove the
//! roadmap's zigzag but keep the path on its wave or arc. The same seed gives the same result.

use super::Stop;
use crate::rng::Rng;
use crate::validity::Validator;

fn seg_len(p: &[f64], dim: usize, i: usize) -> f64 {
    let a = &p[i * dim..(i + 1) * dim];
    let b = &p[(i + 1) * dim..(i + 2) * dim];
    super::dist2(a, b).sqrt()
}

/// Locates arc length `s`: returns the segment index and writes the point into `out`.
fn locate(p: &[f64], dim: usize, cumulative: &[f64], s: f64, out: &mut Vec<f64>) -> usize {
    let nseg = cumulative.len() - 1;
    let mut i = cumulative.partition_point(|&c| c <= s).saturating_sub(1).min(nseg - 1);
    while i + 1 < nseg && cumulative[i + 1] <= s {
        i += 1;
    }
    let len = cumulative[i + 1] - cumulative[i];
    let t = if len > 0.0 { ((s - cumulative[i]) / len).clamp(0.0, 1.0) } else { 0.0 };
    let a = &p[i * dim..(i + 1) * dim];
    let b = &p[(i + 1) * dim..(i + 2) * dim];
    out.clear();
    out.extend(a.iter().zip(b).map(|(x, y)| x + t * (y - x)));
    i
}

/// Euclidean length of the straight segment a→b.
pub fn segment_length(a: &[f64], b: &[f64]) -> f64 {
    super::dist2(a, b).sqrt()
}

/// Shortcut-smooths `path` (flat, `v.dim()` per waypoint) with `iterations` attempts, under
/// `cost` (the cost of a straight segment).
pub fn shortcut<V: Validator, C: Fn(&[f64], &[f64]) -> f64>(
    v: &V,
    mut path: Vec<f64>,
    iterations: usize,
    rng: &mut Rng,
    stop: Stop,
    cost: C,
) -> Vec<f64> {
    let dim = v.dim();
    let mut cumulative = Vec::new();
    // Cost of the path up to each waypoint (recomputed only when the path changes).
    let mut cost_to = Vec::new();
    let mut dirty = true;
    // Scratch buffers, reused across iterations.
    let (mut p1, mut p2, mut out) = (Vec::with_capacity(dim), Vec::with_capacity(dim), Vec::with_capacity(path.len()));
    for _ in 0..iterations {
        let n = path.len() / dim;
        if n < 3 || stop.check().is_some() {
            break;
        }
        if dirty {
            cumulative.clear();
            cumulative.push(0.0);
            cost_to.clear();
            cost_to.push(0.0);
            for i in 0..n - 1 {
                cumulative.push(cumulative[i] + seg_len(&path, dim, i));
                cost_to.push(cost_to[i] + cost(&path[i * dim..(i + 1) * dim], &path[(i + 1) * dim..(i + 2) * dim]));
            }
            dirty = false;
        }
        let total = cumulative[n - 1];
        let (mut s1, mut s2) = (rng.uniform() * total, rng.uniform() * total);
        if s1 > s2 {
            std::mem::swap(&mut s1, &mut s2);
        }
        let i = locate(&path, dim, &cumulative, s1, &mut p1);
        let j = locate(&path, dim, &cumulative, s2, &mut p2);
        if i == j {
            continue;
        }
        let waypoint = |k: usize| &path[k * dim..(k + 1) * dim];
        let old = cost(&p1, waypoint(i + 1)) + (cost_to[j] - cost_to[i + 1]) + cost(waypoint(j), &p2);
        if cost(&p1, &p2) >= old {
            continue;
        }
        if !v.is_free_motion(&p1, &p2) {
            continue;
        }
        // path[0..=i], p1, p2, path[j+1..]
        out.clear();
        out.extend_from_slice(&path[..(i + 1) * dim]);
        if super::dist2(&p1, &path[i * dim..(i + 1) * dim]) > 0.0 {
            out.extend_from_slice(&p1);
        }
        let next = &path[(j + 1) * dim..(j + 2) * dim];
        if super::dist2(&p2, next) > 0.0 {
            out.extend_from_slice(&p2);
        }
        out.extend_from_slice(&path[(j + 1) * dim..]);
        std::mem::swap(&mut path, &mut out);
        dirty = true;
    }
    path
}
