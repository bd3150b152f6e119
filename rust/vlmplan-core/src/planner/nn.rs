//! Static k-d tree for k-nearest-neighbour queries over flat point arrays (any dimension).

use super::dist2;

/// Points per leaf bucket.
const LEAF: usize = 8;

pub struct KdTree {
    dim: usize,
    /// The points, reordered so each subtree is a contiguous range.
    points: Vec<f64>,
    /// Original index of each reordered point.
    index: Vec<u32>,
}

impl KdTree {
    pub fn new(points: &[f64], dim: usize) -> Self {
        let n = points.len() / dim;
        let mut order: Vec<u32> = (0..n as u32).collect();
        build(points, dim, &mut order, 0);
        let mut reordered = Vec::with_capacity(points.len());
        for &i in &order {
            reordered.extend_from_slice(&points[i as usize * dim..(i as usize + 1) * dim]);
        }
        KdTree { dim, points: reordered, index: order }
    }

    #[inline]
    fn point(&self, slot: usize) -> &[f64] {
        &self.points[slot * self.dim..(slot + 1) * self.dim]
    }

    /// The `k` nearest points to `q` other than `exclude`, as (squared distance, index), nearest
    /// first; ties broken by index so results are deterministic.
    pub fn k_nearest(&self, q: &[f64], k: usize, exclude: Option<usize>, out: &mut Vec<(f64, u32)>) {
        out.clear();
        if k == 0 {
            return;
        }
        self.search(0, self.index.len(), 0, q, k, exclude.map(|e| e as u32), out);
    }

    #[allow(clippy::too_many_arguments)]
    fn search(&self, lo: usize, hi: usize, depth: usize, q: &[f64], k: usize, exclude: Option<u32>, out: &mut Vec<(f64, u32)>) {
        if hi - lo <= LEAF {
            for slot in lo..hi {
                let idx = self.index[slot];
                if Some(idx) != exclude {
                    insert(out, k, (dist2(self.point(slot), q), idx));
                }
            }
            return;
        }
        let mid = (lo + hi) / 2;
        let idx = self.index[mid];
        if Some(idx) != exclude {
            insert(out, k, (dist2(self.point(mid), q), idx));
        }
        let axis = depth % self.dim;
        let diff = q[axis] - self.point(mid)[axis];
        let (near, far) = if diff < 0.0 { ((lo, mid), (mid + 1, hi)) } else { ((mid + 1, hi), (lo, mid)) };
        self.search(near.0, near.1, depth + 1, q, k, exclude, out);
        if out.len() < k || diff * diff <= out[out.len() - 1].0 {
            self.search(far.0, far.1, depth + 1, q, k, exclude, out);
        }
    }
}

#[inline]
fn insert(out: &mut Vec<(f64, u32)>, k: usize, item: (f64, u32)) {
    let less = |a: &(f64, u32), b: &(f64, u32)| a.0 < b.0 || (a.0 == b.0 && a.1 < b.1);
    if out.len() == k {
        if !less(&item, &out[k - 1]) {
            return;
        }
        out.pop();
    }
    let pos = out.partition_point(|x| less(x, &item));
    out.insert(pos, item);
}

fn build(points: &[f64], dim: usize, order: &mut [u32], depth: usize) {
    if order.len() <= LEAF {
        return;
    }
    let axis = depth % dim;
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| {
        points[a as usize * dim + axis].total_cmp(&points[b as usize * dim + axis]).then(a.cmp(&b))
    });
    let (left, right) = order.split_at_mut(mid);
    build(points, dim, left, depth + 1);
    build(points, dim, &mut right[1..], depth + 1);
}

/// Nearest neighbours in the plane by a sweep over the points sorted by x: from the query's
/// place in that order, scan outwards while the x gap alone is below the k-th best distance.
/// For a few hundred points this beats a k-d tree by a wide margin.
pub struct SweepXY {
    points: Vec<f64>,
    /// (x, original index), sorted by x then index.
    by_x: Vec<(f64, u32)>,
    /// Position of each original index in `by_x`.
    rank: Vec<u32>,
}

impl SweepXY {
    pub fn new(points: &[f64]) -> Self {
        let n = points.len() / 2;
        let mut by_x: Vec<(f64, u32)> = (0..n).map(|i| (points[2 * i], i as u32)).collect();
        by_x.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut rank = vec![0u32; n];
        for (r, &(_, i)) in by_x.iter().enumerate() {
            rank[i as usize] = r as u32;
        }
        SweepXY { points: points.to_vec(), by_x, rank }
    }

    /// The `k` nearest points to point `i` (not itself), nearest first, ties by index.
    pub fn k_nearest_of(&self, i: usize, k: usize, out: &mut Vec<(f64, u32)>) {
        out.clear();
        if k == 0 {
            return;
        }
        let (qx, qy) = (self.points[2 * i], self.points[2 * i + 1]);
        let r = self.rank[i] as usize;
        let (mut lo, mut hi) = (r, r + 1);
        let n = self.by_x.len();
        loop {
            let bound = if out.len() < k { f64::INFINITY } else { out[k - 1].0 };
            let left = if lo > 0 { Some(qx - self.by_x[lo - 1].0) } else { None };
            let right = if hi < n { Some(self.by_x[hi].0 - qx) } else { None };
            let step_left = match (left, right) {
                (Some(l), Some(rr)) => l <= rr,
                (Some(_), None) => true,
                (None, Some(_)) => false,
                (None, None) => break,
            };
            let gap = if step_left { left.unwrap_or(0.0) } else { right.unwrap_or(0.0) };
            if gap * gap > bound {
                break;
            }
            let j = if step_left {
                lo -= 1;
                self.by_x[lo].1
            } else {
                hi += 1;
                self.by_x[hi - 1].1
            } as usize;
            let dx = self.points[2 * j] - qx;
            let dy = self.points[2 * j + 1] - qy;
            insert(out, k, (dx * dx + dy * dy, j as u32));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn sweep_matches_brute_force() {
        let mut rng = Rng::new(11);
        let pts: Vec<f64> = (0..600).map(|_| rng.uniform()).collect();
        let sweep = SweepXY::new(&pts);
        let mut out = Vec::new();
        for i in 0..300 {
            sweep.k_nearest_of(i, 10, &mut out);
            let q = &pts[i * 2..i * 2 + 2];
            let mut brute: Vec<(f64, u32)> =
                (0..300).filter(|&j| j != i).map(|j| (dist2(&pts[j * 2..j * 2 + 2], q), j as u32)).collect();
            brute.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            assert_eq!(out, brute[..10].to_vec());
        }
    }

    #[test]
    fn matches_brute_force() {
        for dim in [2usize, 3, 7] {
            let mut rng = Rng::new(dim as u64);
            let pts: Vec<f64> = (0..300 * dim).map(|_| rng.uniform()).collect();
            let tree = KdTree::new(&pts, dim);
            let mut out = Vec::new();
            for i in 0..300 {
                let q = &pts[i * dim..(i + 1) * dim];
                tree.k_nearest(q, 10, Some(i), &mut out);
                let mut brute: Vec<(f64, u32)> =
                    (0..300).filter(|&j| j != i).map(|j| (dist2(&pts[j * dim..(j + 1) * dim], q), j as u32)).collect();
                brute.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                assert_eq!(out, brute[..10].to_vec());
            }
        }
    }
}
