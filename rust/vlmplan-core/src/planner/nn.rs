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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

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
