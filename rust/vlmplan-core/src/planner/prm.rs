//! PRM on a roadmap shared by the PRM runs of a batch (Kavraki, Švestka, Latombe & Overmars,
//! "Probabilistic roadmaps for path planning in high-dimensional configuration spaces", 1996),
//! checked lazily (Bohlin & Kavraki, "Path planning using lazy PRM", ICRA 2000).
//!
//! ## The roadmap
//! A [`Roadmap`] is built once per batch (and PRM settings) from the batch seed, in levels:
//! level 0 holds the start, the goal and `samples` free uniform samples, each connected to its
//! `k_neighbors` nearest nodes; each further level adds `samples` more — half uniform, half
//! Gaussian samples near obstacle boundaries (Boor, Overmars & van der Stappen, "The Gaussian
//! sampling strategy for probabilistic roadmap planners", ICRA 1999) — and the first further
//! level also the waypoints of free paths from start to goal with their edges known free: the
//! first paths the batch's BiRRT runs found (see [`crate::batch`]), or else one seeded
//! RRT-Connect run's, so a problem RRT-Connect solves is connected. Edges are checked only when a
//! search needs them, always in the same direction, and each result is kept (atomically) for
//! every run: an edge's state is a function of the edge alone, so the order in which runs check
//! edges cannot change what any run returns, and the roadmap's content is a function of the
//! batch seed alone — the same seed gives the same candidates whatever the thread count.
//!
//! ## A run
//! Each run searches the roadmap with its own seeded edge cost (below) by A*, checks the edges
//! of the path found, and searches again without the blocked ones until a path is free (the
//! cheapest free path of the roadmap under its cost); where motion checks are cheap (see
//! [`Validator::cheap_motion_checks`]) the one search checks edges as it reaches them instead
//! (Lazy Weighted A*), which ends with the same path. When the level holds no free path the run
//! moves to the next level, up to `max_samples` (in a batch, a run that needs a level beyond the
//! first first waits for the batch's seed paths; the wait is not counted in its time limit, as
//! when the PRM runs began after the BiRRT runs). Edge costs are computed per run when its search
//! first reaches an edge. A run with a shaped cost (below) then compares the path with its
//! *guide*, the polyline through the start, [`GUIDE_POINTS`] points of its reference curve
//! (clamped to the bounds) and the goal: if the guide costs less and is free (points and
//! motions checked), the run takes it. The path is then shortcut-smoothed under the same cost.
//!
//! ## Edge costs
//! Let S be the start, G the goal, L = |G − S|, u = (G − S)/L, and n a unit vector orthogonal to
//! u (in 2-D the left normal, times the seeded side; in higher dimension a seeded random unit
//! vector orthogonal to u). A point p has the line parameter s(p) = clamp((p − S)·u / L, 0, 1).
//! A shape is a lateral offset profile t(s) defining the reference curve
//! c(s) = S + s·L·u + t(s)·n. An edge (a, b) with midpoint m costs
//!
//! ```text
//! cost(a, b) = |b − a| · (1 + λ · (|m − c(s(m))| / w)²),    w = WIDTH · L
//! ```
//!
//! - `shortest`: cost(a, b) = |b − a| (no reference curve); in the roadmap search each edge's
//!   length is multiplied by 1 + 0.3·h, h ∈ [0, 1) a hash of the edge and the run's seed
//!   ([`SHORTEST_NOISE`]), so runs sharing a roadmap take different near-shortest routes.
//! - `sinusoidal`: t(s) = A·sin(2π·P·s + φ), amplitude A = α·L with α ~ U[0.10, 0.25],
//!   period count P ∈ {1, 1.5, 2} and phase φ ∈ {0, π} (which side the first lobe bulges), all seeded.
//! - `circular`: the circular arc through S and G with sagitta h = β·L, β ~ U[0.2, 0.45], bulging
//!   to a seeded side σ = ±1: t(s) = σ·(√(R² − ((s − ½)·L)²) − (R − h)), R = (L²/4 + h²) / (2h).
//!
//! λ = [`SHAPE_WEIGHT`], WIDTH = [`SHAPE_WIDTH`]. A* then prefers edges near the curve, so on an
//! open floor the three costs give a straight, a wavy and an arched path.

use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::sync::atomic::{AtomicU8, Ordering as AtomicOrdering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use super::birrt::{self, BiRrtSettings};
use super::nn::{self, Grid2, KdTree};
use super::{dist2, smooth, PlanOutcome, PlanStatus, Stop};
use crate::rng::{derive_seed, Rng};
use crate::validity::Validator;

/// λ in the shaped edge cost.
pub const SHAPE_WEIGHT: f64 = 8.0;
/// w / L in the shaped edge cost.
pub const SHAPE_WIDTH: f64 = 0.05;

/// Relative edge-length noise of the `shortest` cost (see `EdgeCost::edge_cost`).
pub const SHORTEST_NOISE: f64 = 0.3;
/// Interior points of a shaped run's guide (its reference curve at s = k / (GUIDE_POINTS + 1)).
pub const GUIDE_POINTS: usize = 12;

/// Configuration dimensions up to this compute edge costs without allocating.
pub const MAX_DIM: usize = 16;

/// The edge-cost variant of a PRM run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PrmCost {
    Shortest,
    Sinusoidal,
    Circular,
}

impl PrmCost {
    pub fn as_str(&self) -> &'static str {
        match self {
            PrmCost::Shortest => "shortest",
            PrmCost::Sinusoidal => "sinusoidal",
            PrmCost::Circular => "circular",
        }
    }
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "shortest" => Some(PrmCost::Shortest),
            "sinusoidal" => Some(PrmCost::Sinusoidal),
            "circular" => Some(PrmCost::Circular),
            _ => None,
        }
    }
    pub const ALL: [PrmCost; 3] = [PrmCost::Shortest, PrmCost::Sinusoidal, PrmCost::Circular];
}

/// Settings of one PRM run.
#[derive(Debug, Clone, PartialEq)]
pub struct PrmSettings {
    /// Free samples in the first roadmap level (start and goal come on top).
    pub samples: usize,
    /// Neighbours each node is connected to.
    pub k_neighbors: usize,
    /// The roadmap grows by `samples` (and an RRT-Connect path) at a time up to this many.
    pub max_samples: usize,
    pub time_limit: Option<Duration>,
    /// Cost-aware shortcut attempts on the found path (0 = the raw roadmap path).
    pub shortcut_iterations: usize,
}

impl Default for PrmSettings {
    fn default() -> Self {
        PrmSettings {
            samples: 300,
            k_neighbors: 10,
            max_samples: 2400,
            time_limit: Some(Duration::from_secs(5)),
            shortcut_iterations: 60,
        }
    }
}

/// The reference curve of a shaped cost.
enum Profile {
    None,
    Sine { amplitude: f64, periods: f64, phase: f64 },
    Arc { radius: f64, sagitta: f64, side: f64 },
}

struct EdgeCost {
    start: Vec<f64>,
    unit: Vec<f64>,
    normal: Vec<f64>,
    length: f64,
    profile: Profile,
    /// The run's seed for the `shortest` cost's edge noise.
    noise_seed: u64,
}

impl EdgeCost {
    fn new(cost: PrmCost, start: &[f64], goal: &[f64], rng: &mut Rng) -> Self {
        let dim = start.len();
        let length = dist2(start, goal).sqrt();
        let unit: Vec<f64> = if length > 0.0 {
            start.iter().zip(goal).map(|(s, g)| (g - s) / length).collect()
        } else {
            let mut u = vec![0.0; dim];
            u[0] = 1.0;
            u
        };
        let side = if rng.uniform() < 0.5 { 1.0 } else { -1.0 };
        let normal = if dim == 2 {
            vec![-unit[1] * side, unit[0] * side]
        } else {
            // A seeded random direction orthogonal to the start–goal line (Gram–Schmidt).
            loop {
                let mut n: Vec<f64> = (0..dim).map(|_| rng.normal()).collect();
                let dot: f64 = n.iter().zip(&unit).map(|(a, b)| a * b).sum();
                n.iter_mut().zip(&unit).for_each(|(a, b)| *a -= dot * b);
                let norm = n.iter().map(|a| a * a).sum::<f64>().sqrt();
                if norm > 1e-6 {
                    n.iter_mut().for_each(|a| *a /= norm);
                    break n;
                }
            }
        };
        let profile = match cost {
            PrmCost::Shortest => Profile::None,
            PrmCost::Sinusoidal => {
                let amplitude = rng.range(0.10, 0.25) * length;
                let periods = [1.0, 1.5, 2.0][rng.below(3)];
                let phase = if rng.uniform() < 0.5 { 0.0 } else { std::f64::consts::PI };
                Profile::Sine { amplitude, periods, phase }
            }
            PrmCost::Circular => {
                let sagitta = rng.range(0.2, 0.45) * length;
                let radius = (length * length / 4.0 + sagitta * sagitta) / (2.0 * sagitta);
                Profile::Arc { radius, sagitta, side: 1.0 }
            }
        };
        let noise_seed = rng.next_u64();
        EdgeCost { start: start.to_vec(), unit, normal, length, profile, noise_seed }
    }

    fn offset(&self, s: f64) -> f64 {
        match self.profile {
            Profile::None => 0.0,
            Profile::Sine { amplitude, periods, phase } => {
                amplitude * (std::f64::consts::TAU * periods * s + phase).sin()
            }
            Profile::Arc { radius, sagitta, side } => {
                let x = (s - 0.5) * self.length;
                side * ((radius * radius - x * x).max(0.0).sqrt() - (radius - sagitta))
            }
        }
    }

    /// Distance of `p` from the reference curve.
    fn deviation(&self, p: &[f64]) -> f64 {
        if self.length == 0.0 {
            return 0.0;
        }
        let along: f64 = p.iter().zip(&self.start).zip(&self.unit).map(|((x, s), u)| (x - s) * u).sum();
        let s = (along / self.length).clamp(0.0, 1.0);
        let t = self.offset(s);
        let mut d2 = 0.0;
        for (k, &x) in p.iter().enumerate() {
            let c = self.start[k] + s * self.length * self.unit[k] + t * self.normal[k];
            d2 += (x - c) * (x - c);
        }
        d2.sqrt()
    }

    /// [`Self::deviation`] in the plane, written out (the same operations in the same order, so
    /// the same result to the bit, at a fraction of the cost of the loops over slices).
    #[inline]
    fn deviation2(&self, p: [f64; 2]) -> f64 {
        if self.length == 0.0 {
            return 0.0;
        }
        let (st, un, no) = (&self.start[..2], &self.unit[..2], &self.normal[..2]);
        let along = (p[0] - st[0]) * un[0] + (p[1] - st[1]) * un[1];
        let s = (along / self.length).clamp(0.0, 1.0);
        let t = self.offset(s);
        let c0 = st[0] + s * self.length * un[0] + t * no[0];
        let c1 = st[1] + s * self.length * un[1] + t * no[1];
        ((p[0] - c0) * (p[0] - c0) + (p[1] - c1) * (p[1] - c1)).sqrt()
    }

    /// The cost of a long straight segment: the sum of the costs of pieces no longer than the
    /// curve's width w (so a long edge cannot cut across the wave at the price of its midpoint).
    fn segment_cost(&self, a: &[f64], b: &[f64]) -> f64 {
        let pieces = (dist2(a, b).sqrt() / (SHAPE_WIDTH * self.length)).ceil() as usize;
        self.cost_in_pieces(a, b, pieces.max(1))
    }

    /// The run's guide: the start, [`GUIDE_POINTS`] points of the reference curve (clamped to
    /// `lower`/`upper`) and the goal, flat; `None` for a cost without a curve.
    fn guide(&self, goal: &[f64], lower: &[f64], upper: &[f64]) -> Option<Vec<f64>> {
        if matches!(self.profile, Profile::None) || self.length == 0.0 {
            return None;
        }
        let mut p = self.start.clone();
        for k in 1..=GUIDE_POINTS {
            let s = k as f64 / (GUIDE_POINTS + 1) as f64;
            let t = self.offset(s);
            for (i, (lo, hi)) in lower.iter().zip(upper).enumerate() {
                let c = self.start[i] + s * self.length * self.unit[i] + t * self.normal[i];
                p.push(c.clamp(*lo, *hi));
            }
        }
        p.extend_from_slice(goal);
        Some(p)
    }

    /// The cost of roadmap edge `e` (length `len`, midpoint `mid`) in a search: [`Self::cost_at`], and for the
    /// `shortest` cost its length times `1 + SHORTEST_NOISE · h`, `h` in [0, 1) a hash of the
    /// edge and the run's seed, so that the runs sharing a roadmap take different near-shortest
    /// routes (their paths are then shortcut by length alone).
    fn edge_cost(&self, e: usize, len: f64, mid: &[f64]) -> f64 {
        let c = self.cost_at(len, mid);
        if !matches!(self.profile, Profile::None) {
            return c;
        }
        let mut h = self.noise_seed ^ (e as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let u = (crate::rng::splitmix64(&mut h) >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        c * (1.0 + SHORTEST_NOISE * u)
    }

    /// The edge cost of the module docs of a segment of length `len` whose midpoint is `mid`:
    /// `len · (1 + λ · (deviation of mid / w)²)`, what [`Self::cost_in_pieces`] sums over pieces
    /// (a roadmap edge is one piece: its length and midpoint, `a + 0.5 (b − a)`, are its level's).
    #[inline]
    fn cost_at(&self, len: f64, mid: &[f64]) -> f64 {
        if matches!(self.profile, Profile::None) || self.length == 0.0 {
            return len;
        }
        let w = SHAPE_WIDTH * self.length;
        let d = if let [m0, m1] = mid { self.deviation2([*m0, *m1]) } else { self.deviation(mid) };
        let dev = d / w;
        len * (1.0 + SHAPE_WEIGHT * dev * dev)
    }

    /// Σ over `pieces` equal pieces of a→b of |piece| · (1 + λ · (deviation of its midpoint / w)²).
    fn cost_in_pieces(&self, a: &[f64], b: &[f64], pieces: usize) -> f64 {
        let len = dist2(a, b).sqrt();
        if matches!(self.profile, Profile::None) || self.length == 0.0 {
            return len;
        }
        let piece_len = len / pieces as f64;
        if let ([a0, a1], [b0, b1]) = (a, b) {
            let mut total = 0.0;
            for k in 0..pieces {
                let t = (k as f64 + 0.5) / pieces as f64;
                total += self.cost_at(piece_len, &[a0 + t * (b0 - a0), a1 + t * (b1 - a1)]);
            }
            return total;
        }
        let mut stack = [0.0; MAX_DIM];
        let mut heap = Vec::new();
        let m: &mut [f64] = if a.len() <= MAX_DIM {
            &mut stack[..a.len()]
        } else {
            heap.resize(a.len(), 0.0);
            &mut heap
        };
        let mut total = 0.0;
        for k in 0..pieces {
            let t = (k as f64 + 0.5) / pieces as f64;
            m.iter_mut().zip(a.iter().zip(b)).for_each(|(o, (x, y))| *o = x + t * (y - x));
            total += self.cost_at(piece_len, m);
        }
        total
    }
}

/// Edge states (shared by the runs: see the module docs).
const UNKNOWN: u8 = 0;
const FREE: u8 = 1;
const BLOCKED: u8 = 2;

/// One level of a [`Roadmap`]: its nodes (0 the start, 1 the goal), edges and their states.
pub struct Level {
    dim: usize,
    nodes: Vec<f64>,
    /// Each edge's end nodes, in the direction it is checked.
    edges: Vec<[u32; 2]>,
    states: Vec<AtomicU8>,
    /// Each node's k nearest neighbours as found when it was connected: node i's are
    /// `near[near_start[i]..near_start[i + 1]]` (to avoid adding an edge twice).
    near: Vec<u32>,
    near_start: Vec<u32>,
    /// Adjacency in compressed form: node i's (neighbour, edge) pairs are
    /// `adjacency[adjacency_start[i]..adjacency_start[i + 1]]`, in the order the edges were made.
    adjacency: Vec<(u32, u32)>,
    adjacency_start: Vec<u32>,
    /// Per edge its length and its midpoint (`dim` numbers), and per node its distance to the
    /// goal: what every run's search needs, computed once with the adjacency (the same
    /// operations a search would do, so the same bits).
    edge_len: Vec<f64>,
    edge_mid: Vec<f64>,
    to_goal: Vec<f64>,
    /// Free samples drawn (nodes other than the start and goal).
    samples: usize,
}

impl Level {
    fn node(&self, i: usize) -> &[f64] {
        &self.nodes[i * self.dim..(i + 1) * self.dim]
    }
    fn len(&self) -> usize {
        self.nodes.len() / self.dim
    }
    fn near_of(&self, i: usize) -> &[u32] {
        &self.near[self.near_start[i] as usize..self.near_start[i + 1] as usize]
    }
    /// Nodes in the roadmap (start and goal included).
    pub fn nodes(&self) -> usize {
        self.len()
    }
    /// Edges, and how many of them are known free and known blocked.
    pub fn edge_counts(&self) -> (usize, usize, usize) {
        let count = |s| self.states.iter().filter(|x| x.load(AtomicOrdering::Relaxed) == s).count();
        (self.edges.len(), count(FREE), count(BLOCKED))
    }

    /// Connects nodes `from..len` to their k nearest neighbours among all nodes (older nodes
    /// keep their edges); the caller rebuilds the adjacency.
    fn connect(&mut self, from: usize, k: usize) {
        let n = self.len();
        let k = k.min(n.saturating_sub(1));
        if self.near_start.is_empty() {
            self.near_start.push(0);
        }
        // In the plane a uniform grid, in 3-D a k-d tree; in 7-D with a few hundred nodes a
        // linear scan is fastest.
        let grid = (self.dim == 2).then(|| Grid2::new(&self.nodes));
        let tree = (self.dim > 2 && self.dim <= KD_TREE_MAX_DIM).then(|| KdTree::new(&self.nodes, self.dim));
        let nearest = |i: usize| {
            let mut near = Vec::with_capacity(k);
            match (&grid, &tree) {
                (Some(s), _) => s.k_nearest_of(i, k, &mut near),
                (None, Some(t)) => t.k_nearest(self.node(i), k, Some(i), &mut near),
                (None, None) => brute_force_k_nearest(&self.nodes, self.dim, i, k, &mut near),
            }
            near
        };
        let found: Vec<Vec<(f64, u32)>> = (from..n).map(nearest).collect();
        self.edges.reserve((n - from) * k);
        self.near.reserve((n - from) * k);
        for (i, near) in (from..n).zip(found) {
            for &(_, j) in &near {
                // Node j connected earlier in this batch already made the edge if i is among
                // its nearest (older nodes never got edges to the new ones).
                let ju = j as usize;
                if ju >= from && ju < i && self.near_of(ju).contains(&(i as u32)) {
                    continue;
                }
                self.edges.push([i as u32, j]);
                self.states.push(AtomicU8::new(UNKNOWN));
            }
            self.near.extend(near.iter().map(|&(_, j)| j));
            self.near_start.push(self.near.len() as u32);
        }
    }

    /// The adjacency over all edges (counting sort by node), and what every search needs of the
    /// level (edge lengths and midpoints, distances to the goal).
    fn rebuild_adjacency(&mut self) {
        let n = self.len();
        let mut start = vec![0u32; n + 1];
        for e in &self.edges {
            start[e[0] as usize + 1] += 1;
            start[e[1] as usize + 1] += 1;
        }
        for i in 0..n {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        self.adjacency.clear();
        self.adjacency.resize(2 * self.edges.len(), (0, 0));
        for (ei, e) in self.edges.iter().enumerate() {
            for (u, w) in [(e[0], e[1]), (e[1], e[0])] {
                self.adjacency[fill[u as usize] as usize] = (w, ei as u32);
                fill[u as usize] += 1;
            }
        }
        self.adjacency_start = start;
        let dim = self.dim;
        self.edge_len.clear();
        self.edge_mid.clear();
        for e in &self.edges {
            let (a, b) = (&self.nodes[e[0] as usize * dim..][..dim], &self.nodes[e[1] as usize * dim..][..dim]);
            self.edge_len.push(dist2(a, b).sqrt());
            self.edge_mid.extend(a.iter().zip(b).map(|(x, y)| x + 0.5 * (y - x)));
        }
        let goal = &self.nodes[dim..2 * dim];
        self.to_goal = self.nodes.chunks_exact(dim).map(|q| dist2(q, goal).sqrt()).collect();
    }

    /// Is edge `e` free? Checked on first use, always from its first node to its second, and
    /// remembered for every run.
    fn edge_free<V: Validator>(&self, v: &V, e: usize) -> bool {
        match self.states[e].load(AtomicOrdering::Relaxed) {
            FREE => true,
            BLOCKED => false,
            _ => {
                let [a, b] = self.edges[e];
                v.forget(); // the answer is every run's, whichever thread checks it first
                let ok = v.is_free_motion(self.node(a as usize), self.node(b as usize));
                v.forget(); // nor does the run that checked it keep its end for later checks
                self.states[e].store(if ok { FREE } else { BLOCKED }, AtomicOrdering::Relaxed);
                ok
            }
        }
    }
}

/// The roadmap shared by the PRM runs of a batch: its levels, built on first use (module docs).
pub struct Roadmap {
    start: Vec<f64>,
    goal: Vec<f64>,
    samples: usize,
    k_neighbors: usize,
    time_limit: Option<Duration>,
    seed: u64,
    /// Paths known free (flat waypoints, start to goal) added to the first further level; when
    /// there are none, that level seeds itself with an RRT-Connect run.
    seed_paths: OnceLock<Vec<Vec<f64>>>,
    /// Whether seed paths are still to come ([`Self::expecting_seed_paths`]): the first further
    /// level then waits for them.
    awaits_seed_paths: bool,
    levels: Mutex<Vec<Arc<Level>>>,
}

/// Most seed paths a roadmap takes.
pub const MAX_SEED_PATHS: usize = 5;

/// Candidate configurations drawn (and checked) together when sampling a level: the first free
/// ones in draw order are kept.
const SAMPLE_CHUNK: usize = 64;
/// Step of the RRT-Connect run that seeds a roadmap, as a fraction of the space's diagonal.
const ROADMAP_RRT_STEP: f64 = 0.05;
/// Standard deviation of the Gaussian samples, as a fraction of the space's diagonal.
const GAUSSIAN_SIGMA: f64 = 0.05;

impl Roadmap {
    /// A roadmap from `start` to `goal` (both assumed valid) for PRM `settings`, seeded with
    /// `seed`; nothing is built until a level is asked for.
    pub fn new(start: &[f64], goal: &[f64], settings: &PrmSettings, seed: u64) -> Roadmap {
        Roadmap {
            start: start.to_vec(),
            goal: goal.to_vec(),
            samples: settings.samples.max(1),
            k_neighbors: settings.k_neighbors,
            time_limit: settings.time_limit,
            seed,
            seed_paths: OnceLock::new(),
            awaits_seed_paths: false,
            levels: Mutex::new(Vec::new()),
        }
    }

    /// The same roadmap, its seed paths to be given ([`Self::offer_seed_paths`]) while it is in
    /// use: the first level never uses them and is built at once when asked for; building a
    /// further one waits for them (a batch's PRM runs start while its BiRRT runs are still
    /// finding them).
    pub fn expecting_seed_paths(mut self) -> Roadmap {
        self.awaits_seed_paths = true;
        self
    }

    /// Gives the seed paths: free paths from start to goal (flat waypoints, consecutive ones
    /// joined by free motions; at most [`MAX_SEED_PATHS`] are kept) that the first further level
    /// adds with their edges known free, instead of an RRT-Connect run of its own. Only the first
    /// offer counts.
    pub fn offer_seed_paths(&self, paths: Vec<Vec<f64>>) {
        let _ = self.seed_paths.set(paths.into_iter().take(MAX_SEED_PATHS).collect());
    }

    /// Whether the seed paths are known.
    pub fn has_seed_paths(&self) -> bool {
        self.seed_paths.get().is_some()
    }

    /// The seed paths, waiting for them when they are still to come; `Err` when `stop` says so
    /// first.
    fn wait_seed_paths(&self, stop: &Stop) -> Result<Vec<Vec<f64>>, PlanStatus> {
        let mut spins = 0u32;
        loop {
            if let Some(paths) = self.seed_paths.get() {
                return Ok(paths.clone());
            }
            if !self.awaits_seed_paths {
                return Ok(Vec::new());
            }
            spins = spins.wrapping_add(1);
            if spins % 64 == 0 {
                if let Some(status) = stop.check() {
                    return Err(status);
                }
                std::thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        }
    }

    /// Level `index`, built (with the levels before it) if it does not exist yet. `Err(status)`
    /// when `stop` says so first (nothing half-built is kept).
    pub fn level<V: Validator>(&self, v: &V, index: usize, stop: &Stop) -> Result<Arc<Level>, PlanStatus> {
        let mut levels = self.levels.lock().map_err(|_| PlanStatus::Cancelled)?;
        while levels.len() <= index {
            let next = self.build(v, levels.last().map(|l| &**l), levels.len(), stop)?;
            levels.push(Arc::new(next));
        }
        Ok(levels[index].clone())
    }

    /// Free samples for level `index`: `count` of them, uniform, or (`gaussian`) the free one of
    /// a uniform sample and a Gaussian neighbour when exactly one of them is free.
    fn sample<V: Validator>(
        &self,
        v: &V,
        rng: &mut Rng,
        count: usize,
        gaussian: bool,
        stop: &Stop,
    ) -> Result<Vec<f64>, PlanStatus> {
        let dim = v.dim();
        let (lower, upper) = (v.lower(), v.upper());
        let sigma = GAUSSIAN_SIGMA * dist2(lower, upper).sqrt();
        let mut out = Vec::with_capacity(count * dim);
        let mut drawn = 0;
        // Bounded draws: a space that is almost all obstacle cannot loop forever.
        while out.len() < count * dim && drawn < count * 50 {
            if let Some(s) = stop.check() {
                return Err(s);
            }
            let per = if gaussian { 2 } else { 1 };
            let mut cand = Vec::with_capacity(SAMPLE_CHUNK * per * dim);
            for _ in 0..SAMPLE_CHUNK {
                let base = cand.len();
                for k in 0..dim {
                    cand.push(rng.range(lower[k], upper[k]));
                }
                if gaussian {
                    for k in 0..dim {
                        let x = cand[base + k] + sigma * rng.normal();
                        cand.push(x.clamp(lower[k], upper[k]));
                    }
                }
            }
            drawn += SAMPLE_CHUNK;
            let free: Vec<bool> = cand.chunks_exact(dim).map(|q| v.is_free_sample(q)).collect();
            for (i, q) in cand.chunks_exact(dim * per).enumerate() {
                if out.len() >= count * dim {
                    break;
                }
                if !gaussian {
                    if free[i] {
                        out.extend_from_slice(q);
                    }
                } else if free[2 * i] != free[2 * i + 1] {
                    out.extend_from_slice(if free[2 * i] { &q[..dim] } else { &q[dim..] });
                }
            }
        }
        Ok(out)
    }

    fn build<V: Validator>(&self, v: &V, prev: Option<&Level>, index: usize, stop: &Stop) -> Result<Level, PlanStatus> {
        let dim = v.dim();
        let mut level = match prev {
            Some(p) => Level {
                dim,
                nodes: p.nodes.clone(),
                edges: p.edges.clone(),
                states: p.states.iter().map(|s| AtomicU8::new(s.load(AtomicOrdering::Relaxed))).collect(),
                near: p.near.clone(),
                near_start: p.near_start.clone(),
                adjacency: Vec::new(),
                adjacency_start: Vec::new(),
                edge_len: Vec::new(),
                edge_mid: Vec::new(),
                to_goal: Vec::new(),
                samples: p.samples,
            },
            None => {
                let mut nodes = Vec::with_capacity((self.samples + 2) * dim);
                nodes.extend_from_slice(&self.start);
                nodes.extend_from_slice(&self.goal);
                Level {
                    dim,
                    nodes,
                    edges: Vec::new(),
                    states: Vec::new(),
                    near: Vec::new(),
                    near_start: Vec::new(),
                    adjacency: Vec::new(),
                    adjacency_start: Vec::new(),
                    edge_len: Vec::new(),
                    edge_mid: Vec::new(),
                    to_goal: Vec::new(),
                    samples: 0,
                }
            }
        };
        // The start and goal are connected with the first level's samples.
        let first_new = if prev.is_some() { level.len() } else { 0 };
        let mut rng = Rng::new(derive_seed(self.seed, index as u64));
        let mut path_edges = Vec::new();
        if index == 0 {
            let s = self.sample(v, &mut rng, self.samples, false, stop)?;
            level.nodes.extend_from_slice(&s);
        } else {
            let uniform = self.sample(v, &mut rng, self.samples.div_ceil(2), false, stop)?;
            let gaussian = self.sample(v, &mut rng, self.samples / 2, true, stop)?;
            level.nodes.extend_from_slice(&uniform);
            level.nodes.extend_from_slice(&gaussian);
            if index == 1 {
                // Free paths (the batch's, or one RRT-Connect run's): their waypoints as nodes,
                // their edges known free.
                let mut paths = self.wait_seed_paths(stop)?;
                if paths.is_empty() {
                    // Its step: a twentieth of the space's diagonal (0.5 rad for the Panda, 0.6 m
                    // on a 10 m x 8 m floor).
                    let step_size = ROADMAP_RRT_STEP * dist2(v.lower(), v.upper()).sqrt();
                    let settings =
                        BiRrtSettings { step_size, smooth: false, time_limit: self.time_limit, ..Default::default() };
                    v.forget(); // the shared level is the same whichever run's thread builds it
                    let r = birrt::plan(v, &self.start, &self.goal, &settings, derive_seed(self.seed, u64::MAX), *stop);
                    v.forget();
                    if let Some(s) = stop.check() {
                        return Err(s);
                    }
                    if r.status == PlanStatus::Solved {
                        paths.push(r.path);
                    }
                }
                for path in paths.iter().filter(|p| p.len() >= 2 * dim && p.len() % dim == 0) {
                    let n = path.len() / dim;
                    let mut ids = vec![0u32];
                    for q in path.chunks_exact(dim).take(n - 1).skip(1) {
                        ids.push(level.len() as u32);
                        level.nodes.extend_from_slice(q);
                    }
                    ids.push(1);
                    path_edges.extend(ids.windows(2).map(|w| [w[0], w[1]]));
                }
            }
        }
        level.samples = level.len() - 2;
        level.connect(first_new, self.k_neighbors);
        for e in path_edges {
            level.edges.push(e);
            level.states.push(AtomicU8::new(FREE));
        }
        level.rebuild_adjacency();
        Ok(level)
    }
}

/// Largest dimension for which PRM uses a k-d tree for its neighbour queries.
const KD_TREE_MAX_DIM: usize = 3;

/// The `k` nearest nodes to node `i` (not itself), nearest first, ties by index.
///
/// One pass keeping the `k` best so far in a sorted buffer ([`nn::insert`], the grid's and the
/// k-d tree's too): with k ≪ n few nodes get past the comparison with the current k-th.
fn brute_force_k_nearest(nodes: &[f64], dim: usize, i: usize, k: usize, out: &mut Vec<(f64, u32)>) {
    let q = &nodes[i * dim..(i + 1) * dim];
    out.clear();
    if k == 0 {
        return;
    }
    for (j, p) in nodes.chunks_exact(dim).enumerate() {
        if j == i {
            continue;
        }
        nn::insert(out, k, (dist2(p, q), j as u32));
    }
}

/// A search queue entry: node `node` reached from `parent` over `edge` at cost `g`, with
/// priority `f = g + heuristic`.
#[derive(PartialEq)]
struct QueueItem {
    f: f64,
    g: f64,
    node: u32,
    parent: u32,
    edge: u32,
}
impl Eq for QueueItem {}
impl PartialOrd for QueueItem {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for QueueItem {
    fn cmp(&self, other: &Self) -> Ordering {
        // min-heap on f, ties by node index then edge for determinism
        other.f.total_cmp(&self.f).then_with(|| other.node.cmp(&self.node)).then_with(|| other.edge.cmp(&self.edge))
    }
}

/// Buffers of the graph search, kept across the searches of a run.
#[derive(Default)]
struct Search {
    /// Lowest cost of a queued entry per node whose edge counts as usable (see `search`).
    best: Vec<f64>,
    closed: Vec<bool>,
    /// (parent, edge) of each closed node.
    prev: Vec<(u32, u32)>,
    heap: BinaryHeap<QueueItem>,
}

/// A path found by [`search`]: its nodes, the edges between them and its cost.
type FoundPath = (Vec<usize>, Vec<u32>, f64);

/// Queue pops between two checks of the stop condition.
const SEARCH_STOP_CHECK_EVERY: usize = 256;

/// The cheapest path from node 0 (start) to node 1 (goal) over edges not known to be blocked,
/// by A*: every edge costs at least its length, so the straight-line distance to the goal is a
/// consistent lower bound and the search returns the same path as Dijkstra's algorithm while
/// settling fewer nodes. `cost_of` caches the run's edge costs. Returns the nodes, the edges used
/// and the cost, `Ok(None)` when the roadmap holds no path, `Err` when the run must stop.
///
/// With `check_on_reach` the search is Lazy Weighted A* (Cohen, Phillips & Likhachev, 2014, with
/// weight 1): an unchecked edge is checked when the node it leads to comes off the queue, and
/// dropped if blocked, so one search returns the cheapest path over free edges. It checks every
/// edge leading to a settled node, not only the path's; worth it when motion checks are cheap (a
/// disc in the plane), as one search replaces the many of the classic lazy loop. Without it,
/// unchecked edges count as free and the caller checks the returned path (Bohlin & Kavraki) —
/// both end with the cheapest free path.
#[allow(clippy::too_many_arguments)]
fn search<V: Validator>(
    v: &V,
    map: &Level,
    costs: &EdgeCost,
    cost_of: &mut [f64],
    buf: &mut Search,
    check_on_reach: bool,
    stop: &Stop,
) -> Result<Option<FoundPath>, PlanStatus> {
    let n = map.len();
    let dim = map.dim;
    let heuristic = |v: usize| map.to_goal[v];
    buf.best.clear();
    buf.best.resize(n, f64::INFINITY);
    buf.closed.clear();
    buf.closed.resize(n, false);
    buf.prev.clear();
    buf.prev.resize(n, (u32::MAX, u32::MAX));
    buf.heap.clear();
    buf.best[0] = 0.0;
    buf.heap.push(QueueItem { f: heuristic(0), g: 0.0, node: 0, parent: u32::MAX, edge: u32::MAX });
    let mut pops = 0usize;
    let mut found = None;
    while let Some(QueueItem { g, node, parent, edge, .. }) = buf.heap.pop() {
        pops += 1;
        if pops % SEARCH_STOP_CHECK_EVERY == 0 {
            if let Some(status) = stop.check() {
                return Err(status);
            }
        }
        let u = node as usize;
        if buf.closed[u] {
            continue;
        }
        if edge != u32::MAX && check_on_reach && !map.edge_free(v, edge as usize) {
            continue;
        }
        buf.closed[u] = true;
        buf.prev[u] = (parent, edge);
        if u == 1 {
            found = Some(g);
            break;
        }
        let range = map.adjacency_start[u] as usize..map.adjacency_start[u + 1] as usize;
        for a in range {
            let (w, e) = map.adjacency[a];
            let (w, e) = (w as usize, e as usize);
            let state = map.states[e].load(AtomicOrdering::Relaxed);
            if buf.closed[w] || state == BLOCKED {
                continue;
            }
            // Every edge costs at least its length: skip computing the cost of an edge that
            // cannot improve on the best entry queued for its node.
            if g + map.edge_len[e] >= buf.best[w] {
                continue;
            }
            if cost_of[e].is_nan() {
                cost_of[e] = costs.edge_cost(e, map.edge_len[e], &map.edge_mid[e * dim..][..dim]);
            }
            let nd = g + cost_of[e];
            if nd < buf.best[w] {
                // An entry over an unchecked edge may still turn out blocked when reached, so
                // with `check_on_reach` it must not hide costlier entries for the same node.
                if state == FREE || !check_on_reach {
                    buf.best[w] = nd;
                }
                buf.heap.push(QueueItem {
                    f: nd + heuristic(w),
                    g: nd,
                    node: w as u32,
                    parent: u as u32,
                    edge: e as u32,
                });
            }
        }
    }
    let Some(total) = found else { return Ok(None) };
    let mut nodes = vec![1usize];
    let mut edges = Vec::new();
    let mut cur = 1usize;
    while cur != 0 {
        let (p, e) = buf.prev[cur];
        edges.push(e);
        cur = p as usize;
        nodes.push(cur);
    }
    nodes.reverse();
    edges.reverse();
    Ok(Some((nodes, edges, total)))
}

/// Are the interior waypoints of `g` free and every motion between consecutive ones? (Points
/// first: a point inside an obstacle settles it for a state check.)
fn guide_free<V: Validator>(v: &V, g: &[f64], dim: usize) -> bool {
    let n = g.len() / dim;
    (1..n - 1).all(|k| v.is_free(&g[k * dim..(k + 1) * dim]))
        && (0..n - 1).all(|k| v.is_free_motion(&g[k * dim..(k + 1) * dim], &g[(k + 1) * dim..(k + 2) * dim]))
}

/// Roadmap seeds are derived from a run's or batch's seed with this stream index (run seeds
/// use the run indices).
pub const ROADMAP_STREAM: u64 = u64::MAX - 1;

/// Plans from `start` to `goal` (both assumed valid) on a roadmap of its own, seeded from `seed`
/// (see [`plan_on`] for runs sharing one).
pub fn plan<V: Validator>(
    v: &V,
    start: &[f64],
    goal: &[f64],
    cost: PrmCost,
    settings: &PrmSettings,
    seed: u64,
    stop: Stop,
) -> PlanOutcome {
    let map = Roadmap::new(start, goal, settings, derive_seed(seed, ROADMAP_STREAM));
    plan_on(v, &map, cost, settings, seed, stop)
}

/// One PRM run on the shared roadmap `map` (built for `settings`), with the edge cost `cost`
/// shaped by `seed` (module docs).
pub fn plan_on<V: Validator>(
    v: &V,
    map: &Roadmap,
    cost: PrmCost,
    settings: &PrmSettings,
    seed: u64,
    stop: Stop,
) -> PlanOutcome {
    let batch_stop = stop;
    let mut started = Instant::now();
    let mut own_deadline = settings.time_limit.map(|l| started + l);
    let mut stop = batch_stop.with_deadline(own_deadline);
    let dim = v.dim();
    let mut rng = Rng::new(seed);
    let costs = EdgeCost::new(cost, &map.start, &map.goal, &mut rng);
    let check_on_reach = v.cheap_motion_checks();
    let mut buf = Search::default();
    let mut index = 0;
    loop {
        if index > 0 && map.awaits_seed_paths && !map.has_seed_paths() {
            // The seed paths the batch's BiRRT runs are still finding: waited for under the
            // batch's stop alone, outside the roadmap's lock (the runs on the levels built go on),
            // and not counted as this run's time (as when the PRM runs began after the BiRRT runs).
            let t = Instant::now();
            if let Err(status) = map.wait_seed_paths(&batch_stop) {
                return PlanOutcome::failed(status, 0, started);
            }
            let waited = t.elapsed();
            started += waited;
            own_deadline = own_deadline.map(|d| d + waited);
            stop = batch_stop.with_deadline(own_deadline);
        }
        let level = match map.level(v, index, &stop) {
            Ok(l) => l,
            Err(status) => return PlanOutcome::failed(status, 0, started),
        };
        let mut cost_of = vec![f64::NAN; level.edges.len()];
        loop {
            if let Some(status) = stop.check() {
                return PlanOutcome::failed(status, level.samples, started);
            }
            let (nodes, edges, _) = match search(v, &level, &costs, &mut cost_of, &mut buf, check_on_reach, &stop) {
                Err(status) => return PlanOutcome::failed(status, level.samples, started),
                Ok(None) => break,
                Ok(Some(found)) => found,
            };
            // Check every edge of the path (not only up to the first blocked one): one search
            // then learns about the whole path, and fewer searches are needed. (After a search
            // with `check_on_reach` all are known free.)
            let mut all_free = true;
            for &e in &edges {
                all_free &= level.edge_free(v, e as usize);
            }
            if all_free {
                let mut p = Vec::with_capacity(nodes.len() * dim);
                for &i in &nodes {
                    p.extend_from_slice(level.node(i));
                }
                let path_cost = |q: &[f64]| -> f64 {
                    q.chunks_exact(dim).zip(q.chunks_exact(dim).skip(1)).map(|(a, b)| costs.segment_cost(a, b)).sum()
                };
                // A shaped run whose guide (its curve, as a polyline) is free and cheaper than the
                // roadmap's path takes the guide: a sparse roadmap (100 samples in 7-D) may hold
                // nothing near the curve, and its cheapest path is then the straight start–goal
                // edge whatever the shape.
                if let Some(g) = costs.guide(&map.goal, v.lower(), v.upper()) {
                    if path_cost(&g) < path_cost(&p) && guide_free(v, &g, dim) {
                        p = g;
                    }
                }
                if settings.shortcut_iterations > 0 {
                    p = smooth::shortcut(v, p, settings.shortcut_iterations, &mut rng, stop, |a, b| {
                        costs.segment_cost(a, b)
                    });
                }
                // The cost reported: the path's under the segment cost, however it was found.
                let total = path_cost(&p);
                return PlanOutcome {
                    status: PlanStatus::Solved,
                    path: p,
                    iterations: level.samples,
                    cost: total,
                    seconds: started.elapsed().as_secs_f64(),
                    unsmoothed: Vec::new(),
                };
            }
        }
        if level.samples >= settings.max_samples {
            return PlanOutcome::failed(PlanStatus::LimitReached, level.samples, started);
        }
        index += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brute_force_k_nearest_is_the_sorted_prefix() {
        let mut rng = Rng::new(3);
        let dim = 7;
        // Coarse coordinates: many equal distances, to exercise the tie order.
        let nodes: Vec<f64> = (0..150 * dim).map(|_| rng.below(3) as f64).collect();
        let mut got = Vec::new();
        for k in [0, 1, 5, 10, 149, 200] {
            for i in [0, 7, 149] {
                brute_force_k_nearest(&nodes, dim, i, k, &mut got);
                let q = &nodes[i * dim..(i + 1) * dim];
                let mut want: Vec<(f64, u32)> = nodes
                    .chunks_exact(dim)
                    .enumerate()
                    .filter(|&(j, _)| j != i)
                    .map(|(j, p)| (dist2(p, q), j as u32))
                    .collect();
                want.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                want.truncate(k);
                assert_eq!(got, want, "k = {k}, node {i}");
            }
        }
    }
}
