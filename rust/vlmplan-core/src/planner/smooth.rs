//! Smoothing. [`reduce`]: greedy vertex reduction (no randomness). [`shortcut`]: seeded
//! shortcut smoothing: pick two random points along the path (uniform by arc length);
//! if the straight motion between them is free and costs less than the stretch of path it would
//! replace, replace that stretch by it. The end points never move. With the path length as cost
//! (BiRRT) every free shortcut is taken; with a PRM's shaped cost the shortcuts remove the
//! roadmap's zigzag but keep the path on its wave or arc. The same seed gives the same result.

use super::Stop;
use crate::rng::Rng;
use crate::validity::Validator;

/// Attempts between two checks of the stop condition (the first included).
const STOP_CHECK_EVERY: usize = 4;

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

/// How many waypoints ahead [`reduce`] looks from each waypoint.
pub const REDUCE_TRIES: usize = 32;

/// Greedy vertex reduction: from the first waypoint, connect straight to the farthest of the
/// next [`REDUCE_TRIES`] waypoints the motion check accepts (farthest first; none: the next
/// waypoint), and go on from there. A tree's path of many short, kinked steps becomes a few long
/// ones for a handful of checks (at most `REDUCE_TRIES` per waypoint kept), with no random
/// numbers drawn; the end points never move.
pub fn reduce<V: Validator>(v: &V, path: Vec<f64>, stop: Stop) -> Vec<f64> {
    let dim = v.dim();
    let n = path.len() / dim;
    if n < 3 {
        return path;
    }
    let waypoint = |k: usize| &path[k * dim..(k + 1) * dim];
    let mut out = Vec::with_capacity(path.len());
    out.extend_from_slice(waypoint(0));
    let mut i = 0;
    while i < n - 1 {
        let mut next = i + 1;
        if stop.check().is_none() {
            let farthest = (i + REDUCE_TRIES).min(n - 1);
            if let Some(j) = (i + 2..=farthest).rev().find(|&j| v.is_free_motion(waypoint(i), waypoint(j))) {
                next = j;
            }
        }
        out.extend_from_slice(waypoint(next));
        i = next;
    }
    out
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
    // Per segment: its length and its cost (kept in step with the path: a shortcut computes
    // the costs of its three new segments only), and their running sums.
    let n0 = path.len() / dim;
    let mut seg_len_of: Vec<f64> = (0..n0.saturating_sub(1)).map(|i| seg_len(&path, dim, i)).collect();
    let mut seg_cost: Vec<f64> = (0..n0.saturating_sub(1))
        .map(|i| cost(&path[i * dim..(i + 1) * dim], &path[(i + 1) * dim..(i + 2) * dim]))
        .collect();
    let mut cumulative = Vec::new();
    let mut cost_to = Vec::new();
    let mut dirty = true;
    // Scratch buffers, reused across iterations.
    let (mut p1, mut p2, mut out) = (Vec::with_capacity(dim), Vec::with_capacity(dim), Vec::with_capacity(path.len()));
    let (mut new_len, mut new_cost) = (Vec::new(), Vec::new());
    for iteration in 0..iterations {
        let n = path.len() / dim;
        if n < 3 || (iteration % STOP_CHECK_EVERY == 0 && stop.check().is_some()) {
            break;
        }
        if dirty {
            cumulative.clear();
            cumulative.push(0.0);
            cost_to.clear();
            cost_to.push(0.0);
            for i in 0..n - 1 {
                cumulative.push(cumulative[i] + seg_len_of[i]);
                cost_to.push(cost_to[i] + seg_cost[i]);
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
        let head = cost(&p1, waypoint(i + 1));
        let tail = cost(waypoint(j), &p2);
        let old = head + (cost_to[j] - cost_to[i + 1]) + tail;
        let direct = cost(&p1, &p2);
        if direct >= old {
            continue;
        }
        if !v.is_free_motion(&p1, &p2) {
            continue;
        }
        // path[0..=i], p1, p2, path[j+1..]
        out.clear();
        new_len.clear();
        new_cost.clear();
        out.extend_from_slice(&path[..(i + 1) * dim]);
        new_len.extend_from_slice(&seg_len_of[..i]);
        new_cost.extend_from_slice(&seg_cost[..i]);
        let mut last: &[f64] = waypoint(i);
        if super::dist2(&p1, last) > 0.0 {
            out.extend_from_slice(&p1);
            new_len.push(super::dist2(last, &p1).sqrt());
            new_cost.push(cost(last, &p1));
            last = &p1;
        }
        let next = waypoint(j + 1);
        if super::dist2(&p2, next) > 0.0 {
            out.extend_from_slice(&p2);
            new_len.push(super::dist2(last, &p2).sqrt());
            new_cost.push(if last == p1.as_slice() { direct } else { cost(last, &p2) });
            last = &p2;
        }
        new_len.push(super::dist2(last, next).sqrt());
        new_cost.push(cost(last, next));
        new_len.extend_from_slice(&seg_len_of[j + 1..]);
        new_cost.extend_from_slice(&seg_cost[j + 1..]);
        out.extend_from_slice(&path[(j + 1) * dim..]);
        std::mem::swap(&mut path, &mut out);
        std::mem::swap(&mut seg_len_of, &mut new_len);
        std::mem::swap(&mut seg_cost, &mut new_cost);
        dirty = true;
    }
    path
}
