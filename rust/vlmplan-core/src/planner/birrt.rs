//! BiRRT: RRT-Connect (Kuffner & LaValle, "RRT-Connect: An efficient approach to single-query
//! path planning", ICRA 2000). Two trees, one from the start and one from the goal; each
//! iteration extends one tree one step towards a random sample (the other tree's root with
//! probability `goal_bias`) and then greedily connects the other tree to the new node. The found
//! path is shortcut-smoothed by default ([`super::smooth`]), as pybullet-planning's `birrt` does.

use std::time::{Duration, Instant};

use super::{dist2, smooth, PlanOutcome, PlanStatus, Stop};
use crate::path;
use crate::rng::Rng;
use crate::validity::Validator;

/// Settings of one BiRRT run.
#[derive(Debug, Clone, PartialEq)]
pub struct BiRrtSettings {
    /// Longest edge added in one extension (configuration-space units).
    pub step_size: f64,
    /// Probability of extending towards the other tree's root instead of a random sample.
    pub goal_bias: f64,
    pub max_iterations: usize,
    pub time_limit: Option<Duration>,
    /// Smooth the found path: vertex reduction (if `reduce_vertices`), then `shortcut_iterations`
    /// random shortcuts.
    pub smooth: bool,
    /// Shortcut attempts when smoothing.
    pub shortcut_iterations: usize,
    /// When smoothing, first join each waypoint straight to the farthest of the next
    /// [`smooth::REDUCE_TRIES`] waypoints the motion check accepts ([`smooth::reduce`]).
    pub reduce_vertices: bool,
}

impl Default for BiRrtSettings {
    fn default() -> Self {
        BiRrtSettings {
            step_size: 0.3,
            goal_bias: 0.05,
            max_iterations: 20_000,
            time_limit: Some(Duration::from_secs(5)),
            smooth: true,
            shortcut_iterations: 60,
            reduce_vertices: false,
        }
    }
}

/// Iterations, and connect-loop extensions, between two checks of the stop condition (reading
/// the clock costs about as much as a navigation extension).
const STOP_CHECK_EVERY: usize = 16;

#[derive(PartialEq)]
enum Extend {
    Trapped,
    Advanced(usize),
    Reached(usize),
}

/// Nodes per block of [`Tree::lanes`].
const LANES: usize = 8;

struct Tree {
    dim: usize,
    nodes: Vec<f64>,
    parent: Vec<u32>,
    /// The nodes again for the nearest-neighbour scan, as `f32` in blocks of [`LANES`] nodes
    /// stored coordinate by coordinate (block `b`, coordinate `k`, node `b·LANES + l` at
    /// `(b·dim + k)·LANES + l`; unused slots of the last block are infinite), so the scan
    /// compares a block of nodes per instruction.
    lanes: Vec<f32>,
    /// The query in `f32` (scratch).
    query: Vec<f32>,
}

impl Tree {
    fn new(root: &[f64]) -> Self {
        let mut tree =
            Tree { dim: root.len(), nodes: Vec::new(), parent: Vec::new(), lanes: Vec::new(), query: Vec::new() };
        tree.push(root, u32::MAX as usize);
        tree
    }
    fn len(&self) -> usize {
        self.parent.len()
    }
    fn node(&self, i: usize) -> &[f64] {
        &self.nodes[i * self.dim..(i + 1) * self.dim]
    }
    /// The nearest node and its distance. The scan compares squared distances in `f32` (a
    /// block of [`LANES`] nodes at a time; the first of equals wins); the distance returned is
    /// the `f64` one to the node found. Near-ties within `f32` rounding may go to either node.
    fn nearest(&mut self, q: &[f64]) -> (usize, f64) {
        let dim = self.dim;
        self.query.clear();
        self.query.extend(q.iter().map(|&x| x as f32));
        let mut best = (0, f32::INFINITY);
        for (b, block) in self.lanes.chunks_exact(dim * LANES).enumerate() {
            let mut acc = [0.0f32; LANES];
            for (row, &qk) in block.chunks_exact(LANES).zip(&self.query) {
                for (a, &x) in acc.iter_mut().zip(row) {
                    let d = x - qk;
                    *a += d * d;
                }
            }
            let low = acc.iter().copied().fold(f32::INFINITY, f32::min);
            if low < best.1 {
                let l = acc.iter().position(|&a| a == low).unwrap_or(0);
                best = (b * LANES + l, low);
            }
        }
        (best.0, dist2(self.node(best.0), q).sqrt())
    }
    fn push(&mut self, q: &[f64], parent: usize) -> usize {
        let (i, dim) = (self.len(), self.dim);
        if i % LANES == 0 {
            self.lanes.resize(self.lanes.len() + dim * LANES, f32::INFINITY);
        }
        let (b, l) = (i / LANES, i % LANES);
        for (k, &x) in q.iter().enumerate() {
            self.lanes[(b * dim + k) * LANES + l] = x as f32;
        }
        self.nodes.extend_from_slice(q);
        self.parent.push(parent as u32);
        i
    }
    /// Waypoints from node `i` back to the root.
    fn branch(&self, mut i: usize) -> Vec<f64> {
        let mut out = Vec::new();
        loop {
            out.extend_from_slice(self.node(i));
            let p = self.parent[i];
            if p == u32::MAX {
                return out;
            }
            i = p as usize;
        }
    }
}

fn extend<V: Validator>(v: &V, tree: &mut Tree, target: &[f64], step: f64, scratch: &mut Vec<f64>) -> Extend {
    let (near, d) = tree.nearest(target);
    let reached = d <= step;
    scratch.clear();
    if reached {
        scratch.extend_from_slice(target);
    } else {
        let t = step / d;
        scratch.extend(tree.node(near).iter().zip(target).map(|(a, b)| a + t * (b - a)));
    }
    if !v.is_free_motion(tree.node(near), scratch) {
        return Extend::Trapped;
    }
    let i = tree.push(scratch, near);
    if reached {
        Extend::Reached(i)
    } else {
        Extend::Advanced(i)
    }
}

/// Plans from `start` to `goal` (both assumed valid). Deterministic for a given seed unless a
/// time limit cuts the run short.
pub fn plan<V: Validator>(
    v: &V,
    start: &[f64],
    goal: &[f64],
    settings: &BiRrtSettings,
    seed: u64,
    stop: Stop,
) -> PlanOutcome {
    let started = Instant::now();
    let stop = stop.with_limit(settings.time_limit);
    let dim = v.dim();
    let mut rng = Rng::new(seed);
    let mut a = Tree::new(start);
    let mut b = Tree::new(goal);
    let mut a_is_start = true;
    let mut sample = vec![0.0; dim];
    let mut scratch = Vec::with_capacity(dim);
    let mut target = Vec::with_capacity(dim);
    let (lower, upper) = (v.lower().to_vec(), v.upper().to_vec());

    // The stop condition is checked every STOP_CHECK_EVERY iterations (the first included),
    // and every STOP_CHECK_EVERY extensions in the connect loop too (a connect of many short
    // steps must not outlive a limit).
    let mut extensions: usize = 0;
    for iteration in 0..settings.max_iterations {
        if iteration % STOP_CHECK_EVERY == 0 {
            if let Some(status) = stop.check() {
                return PlanOutcome::failed(status, iteration, started);
            }
        }
        if rng.uniform() < settings.goal_bias {
            sample.copy_from_slice(b.node(0));
        } else {
            for k in 0..dim {
                sample[k] = rng.range(lower[k], upper[k]);
            }
        }
        let new = match extend(v, &mut a, &sample, settings.step_size, &mut scratch) {
            Extend::Trapped => None,
            Extend::Advanced(i) | Extend::Reached(i) => Some(i),
        };
        if let Some(new) = new {
            target.clear();
            target.extend_from_slice(a.node(new));
            // Connect: extend b towards the new node until it is reached or trapped.
            loop {
                extensions += 1;
                if extensions % STOP_CHECK_EVERY == 0 {
                    if let Some(status) = stop.check() {
                        return PlanOutcome::failed(status, iteration, started);
                    }
                }
                match extend(v, &mut b, &target, settings.step_size, &mut scratch) {
                    Extend::Advanced(_) => continue,
                    Extend::Trapped => break,
                    Extend::Reached(j) => {
                        let (s_tree, s_node, g_tree, g_node) =
                            if a_is_start { (&a, new, &b, j) } else { (&b, j, &a, new) };
                        let mut p = s_tree.branch(s_node);
                        reverse_waypoints(&mut p, dim);
                        let g = g_tree.branch(g_node);
                        // The meeting node is in both branches: drop its copy from the goal side.
                        p.extend_from_slice(&g[dim..]);
                        return finish(v, p, settings, &mut rng, stop, iteration + 1, started, start, goal);
                    }
                }
            }
        }
        std::mem::swap(&mut a, &mut b);
        a_is_start = !a_is_start;
    }
    PlanOutcome::failed(PlanStatus::LimitReached, settings.max_iterations, started)
}

#[allow(clippy::too_many_arguments)]
fn finish<V: Validator>(
    v: &V,
    mut p: Vec<f64>,
    settings: &BiRrtSettings,
    rng: &mut Rng,
    stop: Stop,
    iterations: usize,
    started: Instant,
    start: &[f64],
    goal: &[f64],
) -> PlanOutcome {
    let dim = v.dim();
    // Exact end points (they are by construction; this guards against any float drift).
    // Smoothing never moves them.
    p[..dim].copy_from_slice(start);
    let n = p.len();
    p[n - dim..].copy_from_slice(goal);
    let mut unsmoothed = Vec::new();
    if settings.smooth {
        unsmoothed = p.clone();
        if settings.reduce_vertices {
            p = smooth::reduce(v, p, stop);
        }
        p = smooth::shortcut(v, p, settings.shortcut_iterations, rng, stop, smooth::segment_length);
    }
    let cost = path::length(&p, dim);
    PlanOutcome {
        status: PlanStatus::Solved,
        path: p,
        iterations,
        cost,
        seconds: started.elapsed().as_secs_f64(),
        unsmoothed,
    }
}

pub(crate) fn reverse_waypoints(p: &mut [f64], dim: usize) {
    let n = p.len() / dim;
    for i in 0..n / 2 {
        for k in 0..dim {
            p.swap(i * dim + k, (n - 1 - i) * dim + k);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_matches_a_scan_in_f64() {
        for dim in [2usize, 7] {
            let mut rng = Rng::new(dim as u64);
            let root: Vec<f64> = (0..dim).map(|_| rng.range(-3.0, 3.0)).collect();
            let mut tree = Tree::new(&root);
            // Up to 203 nodes: full and partial blocks, clustered and spread.
            for n in 1..203 {
                let q: Vec<f64> = if n % 3 == 0 {
                    tree.node(n / 2).iter().map(|x| x + rng.range(-0.01, 0.01)).collect()
                } else {
                    (0..dim).map(|_| rng.range(-3.0, 3.0)).collect()
                };
                tree.push(&q, 0);
                for _ in 0..5 {
                    let target: Vec<f64> = (0..dim).map(|_| rng.range(-3.5, 3.5)).collect();
                    let truth =
                        (0..tree.len()).map(|i| dist2(tree.node(i), &target).sqrt()).fold(f64::INFINITY, f64::min);
                    let (i, d) = tree.nearest(&target);
                    assert!(i < tree.len());
                    assert_eq!(d, dist2(tree.node(i), &target).sqrt());
                    assert!(d <= truth + 1e-5, "dim {dim}, {} nodes: found {d}, nearest {truth}", tree.len());
                }
                // A node itself is found at distance zero (or a duplicate of it).
                let own = tree.node(n).to_vec();
                assert!(tree.nearest(&own).1 <= 1e-5);
            }
        }
    }
}
