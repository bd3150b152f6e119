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
    fn search(
        &self,
        lo: usize,
        hi: usize,
        depth: usize,
        q: &[f64],
        k: usize,
        exclude: Option<u32>,
        out: &mut Vec<(f64, u32)>,
    ) {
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

/// Order of (squared distance, index) pairs: nearer first, ties by index.
#[inline]
fn less(a: &(f64, u32), b: &(f64, u32)) -> bool {
    a.0 < b.0 || (a.0 == b.0 && a.1 < b.1)
}

/// Inserts `item` into `out`, a list sorted by [`less`] holding at most `k` items (`k` ≥ 1).
#[inline]
pub(crate) fn insert(out: &mut Vec<(f64, u32)>, k: usize, item: (f64, u32)) {
    if out.len() == k {
        if !less(&item, &out[k - 1]) {
            return;
        }
        out.pop();
    }
    // Insertion from the back: k is small and most items land near the end.
    let mut pos = out.len();
    out.push(item);
    while pos > 0 && less(&item, &out[pos - 1]) {
        out[pos] = out[pos - 1];
        pos -= 1;
    }
    out[pos] = item;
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

/// Nearest neighbours in the plane on a uniform grid of about [`GRID_POINTS_PER_CELL`] points
/// per cell: rings of cells are searched outwards from the query's cell until the next ring
/// cannot hold anything nearer than the k-th best. For a few hundred roadmap nodes this is
/// several times faster than a k-d tree.
pub struct Grid2 {
    points: Vec<f64>,
    origin: (f64, f64),
    cell: f64,
    nx: usize,
    ny: usize,
    /// Point indices grouped by cell; cell c holds `items[start[c]..start[c + 1]]`.
    start: Vec<u32>,
    items: Vec<u32>,
}

/// Average points per grid cell.
pub const GRID_POINTS_PER_CELL: f64 = 3.0;

impl Grid2 {
    pub fn new(points: &[f64]) -> Self {
        let n = (points.len() / 2).max(1);
        let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in points.chunks_exact(2) {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
        if !(x1 >= x0 && y1 >= y0) {
            (x0, y0, x1, y1) = (0.0, 0.0, 1.0, 1.0);
        }
        let area = ((x1 - x0) * (y1 - y0)).max(1e-12);
        let cell = (area * GRID_POINTS_PER_CELL / n as f64).sqrt().max(1e-9);
        let nx = (((x1 - x0) / cell).floor() as usize + 1).min(4096);
        let ny = (((y1 - y0) / cell).floor() as usize + 1).min(4096);
        let mut grid =
            Grid2 { points: points.to_vec(), origin: (x0, y0), cell, nx, ny, start: Vec::new(), items: Vec::new() };
        let cells: Vec<usize> = points.chunks_exact(2).map(|p| grid.cell_of(p[0], p[1])).collect();
        let mut count = vec![0u32; nx * ny + 1];
        for &c in &cells {
            count[c + 1] += 1;
        }
        for c in 0..nx * ny {
            count[c + 1] += count[c];
        }
        let mut fill = count.clone();
        let mut items = vec![0u32; cells.len()];
        for (i, &c) in cells.iter().enumerate() {
            items[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        grid.start = count;
        grid.items = items;
        grid
    }

    fn coords(&self, x: f64, y: f64) -> (usize, usize) {
        let cx = (((x - self.origin.0) / self.cell).floor().max(0.0) as usize).min(self.nx - 1);
        let cy = (((y - self.origin.1) / self.cell).floor().max(0.0) as usize).min(self.ny - 1);
        (cx, cy)
    }

    fn cell_of(&self, x: f64, y: f64) -> usize {
        let (cx, cy) = self.coords(x, y);
        cy * self.nx + cx
    }

    /// The `k` nearest points to point `i` (not itself), nearest first, ties by index.
    ///
    /// Rings of cells are scanned outwards from the query's cell, keeping the `k` best so far in
    /// a sorted list (most candidates are rejected by one comparison with the k-th best). The
    /// scan stops once the k-th best is nearer than anything outside the rings scanned: the
    /// bound is the query's distance to the nearest side of the scanned block of cells, sides on
    /// the grid's border excluded (nothing lies beyond them).
    pub fn k_nearest_of(&self, i: usize, k: usize, out: &mut Vec<(f64, u32)>) {
        out.clear();
        if k == 0 {
            return;
        }
        let (qx, qy) = (self.points[2 * i], self.points[2 * i + 1]);
        let (cx, cy) = self.coords(qx, qy);
        let (nx, ny) = (self.nx as isize, self.ny as isize);
        let (cx, cy) = (cx as isize, cy as isize);
        let max_ring = nx.max(ny);
        let scan = |gx: isize, gy: isize, out: &mut Vec<(f64, u32)>| {
            if gx < 0 || gy < 0 || gx >= nx || gy >= ny {
                return;
            }
            let c = gy as usize * self.nx + gx as usize;
            for &j in &self.items[self.start[c] as usize..self.start[c + 1] as usize] {
                if j as usize == i {
                    continue;
                }
                let dx = self.points[2 * j as usize] - qx;
                let dy = self.points[2 * j as usize + 1] - qy;
                insert(out, k, (dx * dx + dy * dy, j));
            }
        };
        for r in 0..=max_ring {
            if r == 0 {
                scan(cx, cy, out);
            } else {
                for gx in cx - r..=cx + r {
                    scan(gx, cy - r, out);
                    scan(gx, cy + r, out);
                }
                for gy in cy - r + 1..=cy + r - 1 {
                    scan(cx - r, gy, out);
                    scan(cx + r, gy, out);
                }
            }
            // Distance from the query to the nearest side of the block of cells
            // cx - r ..= cx + r, cy - r ..= cy + r that has cells beyond it.
            let mut lb = f64::INFINITY;
            if cx - r > 0 {
                lb = lb.min(qx - (self.origin.0 + (cx - r) as f64 * self.cell));
            }
            if cx + r + 1 < nx {
                lb = lb.min(self.origin.0 + (cx + r + 1) as f64 * self.cell - qx);
            }
            if cy - r > 0 {
                lb = lb.min(qy - (self.origin.1 + (cy - r) as f64 * self.cell));
            }
            if cy + r + 1 < ny {
                lb = lb.min(self.origin.1 + (cy + r + 1) as f64 * self.cell - qy);
            }
            if lb == f64::INFINITY {
                break; // every cell scanned
            }
            // `coords` clamps, so a point can sit a rounding error outside its cell.
            let lb = lb.max(0.0);
            if out.len() == k && lb * lb > out[k - 1].0 {
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn grid_matches_brute_force() {
        let mut rng = Rng::new(11);
        let pts: Vec<f64> = (0..600).map(|_| rng.uniform()).collect();
        let grid = Grid2::new(&pts);
        let mut out = Vec::new();
        for i in 0..300 {
            grid.k_nearest_of(i, 10, &mut out);
            let q = &pts[i * 2..i * 2 + 2];
            let mut brute: Vec<(f64, u32)> =
                (0..300).filter(|&j| j != i).map(|j| (dist2(&pts[j * 2..j * 2 + 2], q), j as u32)).collect();
            brute.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            assert_eq!(out, brute[..10].to_vec());
        }
    }

    #[test]
    fn grid_with_fewer_points_than_k_returns_them_all() {
        let pts = [0.0, 0.0, 1.0, 0.0, 0.0, 2.0];
        let grid = Grid2::new(&pts);
        let mut out = Vec::new();
        grid.k_nearest_of(0, 10, &mut out);
        assert_eq!(out, vec![(1.0, 1), (4.0, 2)]);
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
