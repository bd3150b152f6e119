//! The interface between planners and collision worlds (OMPL's split of state validity checker
//! and motion validator, in one trait). Implementations must be `Sync`: one world serves every
//! thread of a batch.

/// A configuration space with bounds, a state validity check and a motion check.
pub trait Validator: Sync {
    /// Degrees of freedom.
    fn dim(&self) -> usize;
    /// Lower and upper bound of each coordinate (where samples are drawn).
    fn lower(&self) -> &[f64];
    fn upper(&self) -> &[f64];
    /// Is the configuration collision-free (and within bounds)?
    fn is_free(&self, q: &[f64]) -> bool;
    /// Is the straight-line motion from `a` to `b` collision-free? `a` is assumed valid.
    fn is_free_motion(&self, a: &[f64], b: &[f64]) -> bool;
    /// A check for random samples (PRM roadmap nodes): may be stricter than [`Self::is_free`]
    /// (never looser) when a stricter check is cheaper. Defaults to `is_free`.
    fn is_free_sample(&self, q: &[f64]) -> bool {
        self.is_free(q)
    }
    /// `true` when [`Self::is_free_motion`] is cheap next to a graph search over a roadmap
    /// (closed-form checks, as for a disc in the plane): PRM then checks edges as its search
    /// reaches them instead of only along candidate paths. Defaults to `false`.
    fn cheap_motion_checks(&self) -> bool {
        false
    }
    /// Drops whatever this validator carries on the calling thread from one check to the next
    /// (the arm world's certified checks reuse the previous motion's end), so that the next
    /// check answers as on a fresh thread: called before each run of a batch and each roadmap
    /// edge (checked once, by whichever run reaches it first), whose answers must not depend on
    /// what the thread ran before. Defaults to nothing.
    fn forget(&self) {}
    /// Distance between two configurations (the metric planners use).
    fn distance(&self, a: &[f64], b: &[f64]) -> f64 {
        crate::planner::dist2(a, b).sqrt()
    }
}

/// Checks a discretised motion: every `resolution` along the segment (and the end), in
/// bisection order so a collision is usually found after few checks (VAMP/OMPL style).
/// The end point `b` is checked with `is_free`, the interior points with `is_free_interior`
/// (a stricter check with a safety margin keeps the motion between samples clear).
pub fn discretized_motion_free<F: Fn(&[f64]) -> bool, G: Fn(&[f64]) -> bool>(
    a: &[f64],
    b: &[f64],
    resolution: f64,
    is_free: F,
    is_free_interior: G,
) -> bool {
    let len = crate::planner::dist2(a, b).sqrt();
    if !is_free(b) {
        return false;
    }
    let steps = (len / resolution).ceil() as usize;
    if steps <= 1 {
        return true;
    }
    let mut q = vec![0.0; a.len()];
    // Bisection order over the interior points 1..steps-1.
    let mut queue = std::collections::VecDeque::new();
    queue.push_back((0usize, steps));
    while let Some((lo, hi)) = queue.pop_front() {
        if hi - lo < 2 {
            continue;
        }
        let mid = (lo + hi) / 2;
        let t = mid as f64 / steps as f64;
        for i in 0..a.len() {
            q[i] = a[i] + t * (b[i] - a[i]);
        }
        if !is_free_interior(&q) {
            return false;
        }
        queue.push_back((lo, mid));
        queue.push_back((mid, hi));
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;

    #[test]
    fn discretized_checks_every_step() {
        let seen = RefCell::new(Vec::new());
        let record = |q: &[f64]| {
            seen.borrow_mut().push(q[0]);
            true
        };
        let ok = discretized_motion_free(&[0.0], &[1.0], 0.1, record, record);
        assert!(ok);
        let mut s = seen.into_inner();
        s.sort_by(f64::total_cmp);
        assert_eq!(s.len(), 10); // end point + 9 interior points
        assert!((s[0] - 0.1).abs() < 1e-12 && (s[9] - 1.0).abs() < 1e-12);
        // a thin obstacle between two samples-of-resolution is found
        let wall = |q: &[f64]| (q[0] - 0.7).abs() > 0.01;
        assert!(!discretized_motion_free(&[0.0], &[1.0], 0.1, wall, wall));
        // the interior check is the one applied between the ends
        assert!(!discretized_motion_free(&[0.0], &[1.0], 0.1, |_| true, |q| q[0] < 0.5));
        assert!(discretized_motion_free(&[0.0], &[1.0], 0.1, |_| true, |q| q[0] < 0.95));
    }
}
