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
    /// Shortcut-smooth the found path.
    pub smooth: bool,
    /// Shortcut attempts when smoothing.
    pub shortcut_iterations: usize,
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
        }
    }
}

/// Connect-loop extensions between two checks of the stop condition.
const STOP_CHECK_EVERY: usize = 16;

#[derive(PartialEq)]
enum Extend {
    Trapped,
    Advanced(usize),
    Reached(usize),
}

struct Tree {
    dim: usize,
    nodes: Vec<f64>,
    parent: Vec<u32>,
}

impl Tree {
    fn new(root: &[f64]) -> Self {
        Tree { dim: root.len(), nodes: root.to_vec(), parent: vec![u32::MAX] }
    }
    fn len(&self) -> usize {
        self.parent.len()
    }
    fn node(&self, i: usize) -> &[f64] {
        &self.nodes[i * self.dim..(i + 1) * self.dim]
    }
    /// The nearest node (first of equals) and its distance. The squared distance is summed over
    /// the first half of the coordinates first: a node already farther than the best so far is
    /// left there (the answer is the full scan's).
    fn nearest(&self, q: &[f64]) -> (usize, f64) {
        let mut best = (0, f64::INFINITY);
        let half = self.dim / 2;
        for (i, n) in self.nodes.chunks_exact(self.dim).enumerate() {
            let head = dist2(&n[..half], &q[..half]);
            if head >= best.1 {
                continue;
            }
            let d = head + dist2(&n[half..], &q[half..]);
            if d < best.1 {
                best = (i, d);
            }
        }
        (best.0, best.1.sqrt())
    }
    fn push(&mut self, q: &[f64], parent: usize) -> usize {
        self.nodes.extend_from_slice(q);
        self.parent.push(parent as u32);
        self.len() - 1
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

    // Extensions since the start: the stop condition is checked every STOP_CHECK_EVERY of
    // them, in the connect loop too (a connect of many short steps must not outlive a limit).
    let mut extensions: usize = 0;
    for iteration in 0..settings.max_iterations {
        if let Some(status) = stop.check() {
            return PlanOutcome::failed(status, iteration, started);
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
    if settings.smooth {
        p = smooth::shortcut(v, p, settings.shortcut_iterations, rng, stop, smooth::segment_length);
    }
    // Exact end points (they are by construction; this guards against any float drift).
    p[..dim].copy_from_slice(start);
    let n = p.len();
    p[n - dim..].copy_from_slice(goal);
    let cost = path::length(&p, dim);
    PlanOutcome { status: PlanStatus::Solved, path: p, iterations, cost, seconds: started.elapsed().as_secs_f64() }
}

pub(crate) fn reverse_waypoints(p: &mut [f64], dim: usize) {
    let n = p.len() / dim;
    for i in 0..n / 2 {
        for k in 0..dim {
            p.swap(i * dim + k, (n - 1 - i) * dim + k);
        }
    }
}
