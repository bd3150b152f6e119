//! Geometric features of a workspace trail (the base path in the plane, or the end-effector path
//! in space), from which the preference scores are computed: length, straightness, turning,
//! zigzag (turn-direction changes), which side of a point the motion passes, and crossings of
//! the segment between two points. Object clearances come from the worlds
//! ([`crate::world::NavWorld::trail_clearances`], [`crate::world::ArmWorld::trail_clearances`]).

use crate::path;

/// Turns smaller than this (radians) are not counted as heading changes.
pub const TURN_THRESHOLD: f64 = 0.2;
/// Trails are resampled to this many segments before turning is measured, so the count does not
/// depend on how many waypoints the planner returned.
pub const TURN_SAMPLES: usize = 40;

/// How a trail relates to one object.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectClearance {
    pub id: String,
    /// Smallest distance from the trail to the object (navigation: from the robot's disc to the
    /// footprint, negative when overlapping; arm: from the tool point to the object's shape).
    pub min: f64,
    /// Mean of that distance over the trail (densified).
    pub mean: f64,
    /// Share of the trail (densified) that lies over the object's footprint.
    pub over: f64,
}

/// Min / mean / over-share of per-point distances (`over` counts points flagged `true`).
pub(crate) fn summarize(id: &str, per_point: impl Iterator<Item = (f64, bool)>) -> ObjectClearance {
    let (mut min, mut sum, mut n, mut over) = (f64::INFINITY, 0.0, 0usize, 0usize);
    for (d, is_over) in per_point {
        min = min.min(d);
        sum += d;
        n += 1;
        over += is_over as usize;
    }
    let n_f = n.max(1) as f64;
    ObjectClearance { id: id.to_string(), min, mean: sum / n_f, over: over as f64 / n_f }
}

#[derive(Debug, Clone, PartialEq)]
pub struct TrailFeatures {
    /// Arc length.
    pub length: f64,
    /// Distance between the two ends.
    pub chord: f64,
    /// Sum of absolute heading changes (radians), in the xy plane.
    pub total_turning: f64,
    /// |sum of signed heading changes| (radians): an arc turns one way (net = total), a
    /// zigzag or a wave turns back (net ≈ 0).
    pub net_turning: f64,
    /// Largest single heading change (radians).
    pub max_turn: f64,
    /// How often the turn direction flips between significant turns (a zigzag or wave flips often).
    pub turn_sign_changes: usize,
}

/// Resamples a flat trail (`dim` per point) to `segments + 1` points evenly spaced by arc length.
pub fn resample(trail: &[f64], dim: usize, segments: usize) -> Vec<f64> {
    let n = trail.len() / dim;
    if n == 0 {
        return Vec::new();
    }
    let total = path::length(trail, dim);
    if n == 1 || total == 0.0 {
        return trail[..dim].repeat(segments + 1);
    }
    let mut out = Vec::with_capacity((segments + 1) * dim);
    let mut seg = 0;
    let mut seg_start = 0.0;
    let seg_len = |i: usize| {
        let a = &trail[i * dim..(i + 1) * dim];
        let b = &trail[(i + 1) * dim..(i + 2) * dim];
        crate::planner::dist2(a, b).sqrt()
    };
    let mut len = seg_len(0);
    for k in 0..=segments {
        let s = total * k as f64 / segments as f64;
        while seg + 1 < n - 1 && seg_start + len < s {
            seg_start += len;
            seg += 1;
            len = seg_len(seg);
        }
        let t = if len > 0.0 { ((s - seg_start) / len).clamp(0.0, 1.0) } else { 0.0 };
        let a = &trail[seg * dim..(seg + 1) * dim];
        let b = &trail[(seg + 1) * dim..(seg + 2) * dim];
        out.extend(a.iter().zip(b).map(|(x, y)| x + t * (y - x)));
    }
    out
}

/// Features of a trail (`dim` = 2 or 3; turning is measured in the xy plane).
pub fn trail_features(trail: &[f64], dim: usize) -> TrailFeatures {
    let n = trail.len() / dim;
    let length = path::length(trail, dim);
    let chord = if n >= 2 {
        let a = &trail[..dim];
        let b = &trail[(n - 1) * dim..];
        crate::planner::dist2(a, b).sqrt()
    } else {
        0.0
    };
    let r = resample(trail, dim, TURN_SAMPLES);
    let headings: Vec<f64> = r
        .chunks_exact(dim)
        .zip(r.chunks_exact(dim).skip(1))
        .filter(|(a, b)| (b[0] - a[0]).hypot(b[1] - a[1]) > 1e-12)
        .map(|(a, b)| (b[1] - a[1]).atan2(b[0] - a[0]))
        .collect();
    let mut total_turning = 0.0;
    let mut signed_turning = 0.0;
    let mut max_turn: f64 = 0.0;
    let mut turn_sign_changes = 0;
    let mut last_sign = 0.0;
    for w in headings.windows(2) {
        let mut d = w[1] - w[0];
        while d > std::f64::consts::PI {
            d -= std::f64::consts::TAU;
        }
        while d < -std::f64::consts::PI {
            d += std::f64::consts::TAU;
        }
        total_turning += d.abs();
        signed_turning += d;
        max_turn = max_turn.max(d.abs());
        if d.abs() >= TURN_THRESHOLD {
            let sign = d.signum();
            if last_sign != 0.0 && sign != last_sign {
                turn_sign_changes += 1;
            }
            last_sign = sign;
        }
    }
    TrailFeatures { length, chord, total_turning, net_turning: signed_turning.abs(), max_turn, turn_sign_changes }
}

/// Which side of the motion `point` (x, y) is on, seen along the trail at its closest approach:
/// +1 the point is on the left (the trail passes to its right), −1 on the right, 0 if the trail
/// passes through it.
pub fn side_of(trail: &[f64], dim: usize, point: [f64; 2]) -> f64 {
    let n = trail.len() / dim;
    let mut best = (f64::INFINITY, 0.0);
    for i in 0..n.saturating_sub(1) {
        let a = [trail[i * dim], trail[i * dim + 1]];
        let b = [trail[(i + 1) * dim], trail[(i + 1) * dim + 1]];
        let d = [b[0] - a[0], b[1] - a[1]];
        let l2 = d[0] * d[0] + d[1] * d[1];
        let t =
            if l2 > 0.0 { (((point[0] - a[0]) * d[0] + (point[1] - a[1]) * d[1]) / l2).clamp(0.0, 1.0) } else { 0.0 };
        let c = [a[0] + t * d[0], a[1] + t * d[1]];
        let dist = (point[0] - c[0]).hypot(point[1] - c[1]);
        if dist < best.0 {
            let cross = d[0] * (point[1] - a[1]) - d[1] * (point[0] - a[0]);
            best = (dist, if dist == 0.0 { 0.0 } else { cross.signum() });
        }
    }
    best.1
}

/// How many times the trail (xy) crosses the segment from `a` to `b`.
pub fn segment_crossings(trail: &[f64], dim: usize, a: [f64; 2], b: [f64; 2]) -> usize {
    let orient = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]);
    let n = trail.len() / dim;
    (0..n.saturating_sub(1))
        .filter(|&i| {
            let p = [trail[i * dim], trail[i * dim + 1]];
            let q = [trail[(i + 1) * dim], trail[(i + 1) * dim + 1]];
            let (d1, d2) = (orient(a, b, p), orient(a, b, q));
            let (d3, d4) = (orient(p, q, a), orient(p, q, b));
            // half-open sides: a trail vertex exactly on the segment's line counts once
            (d1 > 0.0) != (d2 > 0.0) && (d3 > 0.0) != (d4 > 0.0)
        })
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zigzag() -> Vec<f64> {
        (0..9).flat_map(|i| [i as f64, if i % 2 == 0 { 0.0 } else { 0.8 }]).collect()
    }

    #[test]
    fn straight_line_has_no_turning() {
        let f = trail_features(&[0.0, 0.0, 4.0, 0.0, 8.0, 0.0], 2);
        assert!((f.length - 8.0).abs() < 1e-12 && (f.chord - 8.0).abs() < 1e-12);
        assert!(f.total_turning < 1e-9 && f.turn_sign_changes == 0);
    }

    #[test]
    fn zigzag_flips_often_and_an_arc_never() {
        let z = trail_features(&zigzag(), 2);
        assert!(z.turn_sign_changes >= 6, "{z:?}");
        let arc: Vec<f64> = (0..=20)
            .flat_map(|k| {
                let a = std::f64::consts::PI * (1.0 - k as f64 / 20.0);
                [4.0 + 4.0 * a.cos(), 3.0 * a.sin()]
            })
            .collect();
        let a = trail_features(&arc, 2);
        assert_eq!(a.turn_sign_changes, 0, "{a:?}");
        assert!(a.total_turning > 2.0 && a.length > a.chord * 1.2);
        assert!((a.net_turning - a.total_turning).abs() < 1e-9 && z.net_turning < 0.5 * z.total_turning);
    }

    #[test]
    fn sides_and_crossings() {
        let line = [0.0, 0.0, 10.0, 0.0];
        assert_eq!(side_of(&line, 2, [5.0, 1.0]), 1.0); // point on the left of an eastward motion
        assert_eq!(side_of(&line, 2, [5.0, -1.0]), -1.0);
        assert_eq!(segment_crossings(&line, 2, [5.0, -1.0], [5.0, 1.0]), 1);
        assert_eq!(segment_crossings(&line, 2, [5.0, 1.0], [6.0, 2.0]), 0);
        // a vertex exactly on the segment counts once, not zero or twice
        assert_eq!(segment_crossings(&[0.0, 0.0, 5.0, 0.0, 10.0, 0.0], 2, [5.0, -1.0], [5.0, 1.0]), 1);
        // 3-D trails use their xy
        assert_eq!(side_of(&[0.0, 0.0, 1.0, 10.0, 0.0, 1.0], 3, [5.0, -2.0]), -1.0);
    }

    #[test]
    fn resample_keeps_the_ends_and_is_even() {
        let r = resample(&[0.0, 0.0, 3.0, 0.0, 3.0, 1.0], 2, 4);
        assert_eq!(r.len(), 10);
        assert_eq!(&r[..2], &[0.0, 0.0]);
        assert!((r[8] - 3.0).abs() < 1e-12 && (r[9] - 1.0).abs() < 1e-12);
        assert!((r[2] - 1.0).abs() < 1e-12);
    }
}
