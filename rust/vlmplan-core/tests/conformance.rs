//! Conformance harness: every planner × every fixture map; every returned path starts and ends
//! exactly at the query and is re-checked densely (one tenth of a centimetre) by the world's
//! state checker, independently of the motion checks the planner used.

use std::time::Duration;

use vlmplan_core::batch::{run_batch, RunSpec};
use vlmplan_core::path;
use vlmplan_core::planner::birrt::{self, BiRrtSettings};
use vlmplan_core::planner::prm::{self, PrmCost, PrmSettings};
use vlmplan_core::planner::{PlanStatus, Stop};
use vlmplan_core::scene::{ObjectSpec, ShapeSpec};
use vlmplan_core::validity::Validator;
use vlmplan_core::world::NavWorld;

fn wall(id: &str, x0: f64, y0: f64, x1: f64, y1: f64) -> ObjectSpec {
    ObjectSpec {
        id: id.into(),
        label: "wall".into(),
        shape: ShapeSpec::Box { size: [x1 - x0, y1 - y0, 2.5] },
        center: [(x0 + x1) / 2.0, (y0 + y1) / 2.0, 1.25],
        yaw: 0.0,
        obstacle: true,
    }
}

fn column(id: &str, x: f64, y: f64, r: f64) -> ObjectSpec {
    ObjectSpec {
        id: id.into(),
        label: "column".into(),
        shape: ShapeSpec::Cylinder { radius: r, height: 2.0 },
        center: [x, y, 1.0],
        yaw: 0.0,
        obstacle: true,
    }
}

/// name, world, start, goal
fn fixtures() -> Vec<(&'static str, NavWorld, [f64; 2], [f64; 2])> {
    let open = NavWorld::new(&[], ([0.0, 0.0], [10.0, 8.0]), 0.25).expect("open world");
    // Two rooms split by a wall at x = 5 with a 1 m doorway at y in [5, 6].
    let rooms = NavWorld::new(
        &[wall("wall_1", 4.9, 0.0, 5.1, 5.0), wall("wall_2", 4.9, 6.0, 5.1, 8.0), column("column", 2.5, 4.0, 0.4)],
        ([0.0, 0.0], [10.0, 8.0]),
        0.25,
    )
    .expect("two-room world");
    let mut posts = Vec::new();
    for i in 0..4 {
        for j in 0..3 {
            posts.push(column(&format!("post_{i}_{j}"), 2.0 + 2.0 * i as f64, 2.0 + 2.0 * j as f64, 0.3));
        }
    }
    let forest = NavWorld::new(&posts, ([0.0, 0.0], [10.0, 8.0]), 0.25).expect("forest world");
    vec![
        ("open", open, [1.0, 4.0], [9.0, 4.0]),
        ("rooms", rooms, [1.0, 1.0], [9.0, 1.0]),
        ("forest", forest, [0.5, 0.5], [9.5, 7.5]),
    ]
}

fn recheck(world: &NavWorld, p: &[f64], start: [f64; 2], goal: [f64; 2]) {
    assert_eq!(&p[..2], &start);
    assert_eq!(&p[p.len() - 2..], &goal);
    for q in path::densify(p, 2, 0.001).chunks_exact(2) {
        assert!(world.is_free(q), "path point {q:?} is in collision: {:?}", world.collisions(q));
    }
}

#[test]
fn every_planner_on_every_map_gives_collision_free_paths() {
    for (name, world, start, goal) in fixtures() {
        for seed in 0..5 {
            let b = birrt::plan(&world, &start, &goal, &BiRrtSettings::default(), seed, Stop::never());
            assert_eq!(b.status, PlanStatus::Solved, "birrt on {name}");
            recheck(&world, &b.path, start, goal);
            let raw = birrt::plan(
                &world,
                &start,
                &goal,
                &BiRrtSettings { smooth: false, ..Default::default() },
                seed,
                Stop::never(),
            );
            assert!(path::length(&raw.path, 2) >= b.cost - 1e-9, "smoothing never lengthens");
            recheck(&world, &raw.path, start, goal);
            for cost in PrmCost::ALL {
                let r = prm::plan(&world, &start, &goal, cost, &PrmSettings::default(), seed, Stop::never());
                assert_eq!(r.status, PlanStatus::Solved, "prm {cost:?} on {name}");
                recheck(&world, &r.path, start, goal);
            }
        }
    }
}

#[test]
fn doorway_map_paths_go_through_the_door() {
    let (_, world, start, goal) = fixtures().remove(1);
    let b = birrt::plan(&world, &start, &goal, &BiRrtSettings::default(), 3, Stop::never());
    // Crossing x = 5 must happen at y within the doorway [5, 6] (minus the radius).
    let pts: Vec<&[f64]> = b.path.chunks_exact(2).collect();
    let crossing = pts.windows(2).find(|w| (w[0][0] - 5.0) * (w[1][0] - 5.0) <= 0.0).expect("crosses the wall line");
    let t = (5.0 - crossing[0][0]) / (crossing[1][0] - crossing[0][0]);
    let y = crossing[0][1] + t * (crossing[1][1] - crossing[0][1]);
    assert!((5.25..=5.75).contains(&y), "crossed at y = {y}");
}

#[test]
fn prm_costs_give_different_shapes_on_an_open_floor() {
    let (_, world, start, goal) = fixtures().remove(0);
    let max_dev = |p: &[f64]| p.chunks_exact(2).map(|q| (q[1] - 4.0).abs()).fold(0.0, f64::max);
    let lateral_sign_changes = |p: &[f64]| {
        let s: Vec<f64> = p.chunks_exact(2).map(|q| q[1] - 4.0).filter(|d| d.abs() > 0.2).collect();
        s.windows(2).filter(|w| w[0].signum() != w[1].signum()).count()
    };
    for seed in 0..4 {
        let s = prm::plan(&world, &start, &goal, PrmCost::Shortest, &PrmSettings::default(), seed, Stop::never());
        let w = prm::plan(&world, &start, &goal, PrmCost::Sinusoidal, &PrmSettings::default(), seed, Stop::never());
        let c = prm::plan(&world, &start, &goal, PrmCost::Circular, &PrmSettings::default(), seed, Stop::never());
        assert!(max_dev(&s.path) < 1.0, "shortest stays near the line: {}", max_dev(&s.path));
        assert!(max_dev(&c.path) > 1.2, "circular bulges: {}", max_dev(&c.path));
        assert_eq!(lateral_sign_changes(&c.path), 0, "an arc stays on one side");
        assert!(max_dev(&w.path) > 0.6, "sinusoidal leaves the line: {}", max_dev(&w.path));
        assert!(lateral_sign_changes(&w.path) >= 1, "a wave crosses the line");
        assert!(path::length(&s.path, 2) < path::length(&c.path, 2));
    }
}

#[test]
fn batch_is_deterministic_across_thread_counts() {
    let (_, world, start, goal) = fixtures().remove(2);
    let mut specs = vec![RunSpec::BiRrt(BiRrtSettings::default()); 6];
    for c in PrmCost::ALL {
        specs.push(RunSpec::Prm(PrmSettings::default(), c));
    }
    let one = run_batch(&world, &start, &goal, &specs, 42, Some(1), None, None).expect("batch");
    let two = run_batch(&world, &start, &goal, &specs, 42, Some(2), None, None).expect("batch");
    let other = run_batch(&world, &start, &goal, &specs, 43, Some(2), None, None).expect("batch");
    assert_eq!(one.len(), specs.len());
    for (a, b) in one.iter().zip(&two) {
        assert_eq!(a.outcome.path, b.outcome.path);
        assert_eq!(a.seed, b.seed);
    }
    assert_ne!(one[0].outcome.path, other[0].outcome.path);
    assert_ne!(one[0].outcome.path, one[1].outcome.path, "runs differ by their derived seeds");
}

#[test]
fn unreachable_goal_fails_within_the_time_limit() {
    // The goal room is closed by a full wall.
    let world =
        NavWorld::new(&[wall("wall", 4.9, 0.0, 5.1, 8.0)], ([0.0, 0.0], [10.0, 8.0]), 0.25).expect("walled world");
    let specs = vec![
        RunSpec::BiRrt(BiRrtSettings { max_iterations: usize::MAX, time_limit: None, ..Default::default() }),
        RunSpec::Prm(
            PrmSettings { max_samples: usize::MAX, time_limit: None, ..Default::default() },
            PrmCost::Shortest,
        ),
    ];
    let t = std::time::Instant::now();
    let r = run_batch(&world, &[1.0, 4.0], &[9.0, 4.0], &specs, 0, Some(2), Some(Duration::from_millis(300)), None)
        .expect("batch");
    assert!(t.elapsed() < Duration::from_secs(2), "took {:?}", t.elapsed());
    assert!(r.iter().all(|x| x.outcome.status == PlanStatus::Timeout && x.outcome.path.is_empty()));
    // With the default limits it ends by its iteration/sample limits.
    let d = run_batch(
        &world,
        &[1.0, 4.0],
        &[9.0, 4.0],
        &[RunSpec::BiRrt(BiRrtSettings::default()), RunSpec::Prm(PrmSettings::default(), PrmCost::Circular)],
        0,
        Some(1),
        None,
        None,
    )
    .expect("batch");
    assert!(d.iter().all(|x| x.outcome.status == PlanStatus::LimitReached));
}
