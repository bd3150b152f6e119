//! Conformance harness: every planner × every cost × every fixture, for the disc robot and for
//! the Panda; every returned path starts and ends exactly at the query and is re-checked densely
//! (a millimetre for the disc, 2 mrad for the arm) by the world's exact state checker,
//! independently of the motion checks the planner used; batches are deterministic across thread
//! counts; an unreachable goal (the disc) ends by the limits.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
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

/// A floor whose goal room (x > 5.1) is closed by a full wall, and a BiRRT and a PRM run with
/// no limits of their own: only the batch's deadline or cancel can end them.
fn walled_off_with_unlimited_runs() -> (NavWorld, RunSpec, RunSpec) {
    let world =
        NavWorld::new(&[wall("wall", 4.9, 0.0, 5.1, 8.0)], ([0.0, 0.0], [10.0, 8.0]), 0.25).expect("walled world");
    let birrt = RunSpec::BiRrt(BiRrtSettings { max_iterations: usize::MAX, time_limit: None, ..Default::default() });
    let prm = RunSpec::Prm(
        PrmSettings { max_samples: usize::MAX, time_limit: None, ..Default::default() },
        PrmCost::Shortest,
    );
    (world, birrt, prm)
}

#[test]
fn unreachable_goal_fails_within_the_time_limit() {
    let (world, birrt, prm) = walled_off_with_unlimited_runs();
    let specs = vec![birrt, prm];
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

#[test]
fn the_calling_threads_poll_cancels_a_batch_on_any_thread_count() {
    // An unreachable goal and no limits: only the poll can end the batch.
    let (world, birrt, prm) = walled_off_with_unlimited_runs();
    let specs = vec![birrt.clone(), prm, birrt];
    for threads in [1, 2, 3] {
        let caller = std::thread::current().id();
        let calls = AtomicUsize::new(0);
        let elsewhere = AtomicBool::new(false);
        let poll = || {
            if std::thread::current().id() != caller {
                elsewhere.store(true, Ordering::Relaxed);
            }
            // true from the fourth call on: ~200 ms in
            calls.fetch_add(1, Ordering::Relaxed) >= 3
        };
        let t = std::time::Instant::now();
        let r = vlmplan_core::batch::run_batch_with(
            &world,
            &[1.0, 4.0],
            &[9.0, 4.0],
            &specs,
            0,
            Some(threads),
            None,
            None,
            None,
            Some(&poll),
        )
        .expect("batch");
        let took = t.elapsed();
        assert!(took >= Duration::from_millis(150) && took < Duration::from_secs(3), "{threads} threads: {took:?}");
        assert!(!elsewhere.load(Ordering::Relaxed), "{threads} threads: polled off the calling thread");
        assert_eq!(calls.load(Ordering::Relaxed), 4, "{threads} threads: the poll is made until it fires");
        assert!(
            r.iter().all(|x| x.outcome.status == PlanStatus::Cancelled && x.outcome.path.is_empty()),
            "{threads} threads: {:?}",
            r.iter().map(|x| x.outcome.status).collect::<Vec<_>>()
        );
    }
}

// ------------------------------------------------------------------------------------ the arm

mod arm {
    use std::path::PathBuf;
    use std::sync::Arc;

    use vlmplan_core::batch::{run_batch, RunSpec};
    use vlmplan_core::path;
    use vlmplan_core::planner::birrt::{self, BiRrtSettings};
    use vlmplan_core::planner::prm::{self, PrmCost, PrmSettings};
    use vlmplan_core::planner::{PlanStatus, Stop};
    use vlmplan_core::rng::Rng;
    use vlmplan_core::robot::ArmRobot;
    use vlmplan_core::scene::{ObjectSpec, ShapeSpec};
    use vlmplan_core::validity::Validator;
    use vlmplan_core::world::ArmWorld;

    /// Dense re-check step (radians, Euclidean in joint space): a tenth of the old 0.02 rad
    /// planning resolution, far finer than any piece the certified check leaves unchecked.
    const RECHECK: f64 = 0.002;

    fn urdf() -> PathBuf {
        let data = match std::env::var_os("PYBULLET_DATA") {
            Some(dir) => PathBuf::from(dir),
            None => {
                let script = "import pybullet_data; print(pybullet_data.getDataPath())";
                let out = std::process::Command::new("python3").args(["-c", script]).output().expect("python3");
                PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
            }
        };
        data.join("franka_panda").join("panda.urdf")
    }

    fn robot() -> Arc<ArmRobot> {
        ArmRobot::panda_shared(&urdf(), 0.0).expect("set PYBULLET_DATA to pybullet_data's directory")
    }

    fn cuboid(id: &str, size: [f64; 3], center: [f64; 3], yaw: f64) -> ObjectSpec {
        ObjectSpec { id: id.into(), label: id.into(), shape: ShapeSpec::Box { size }, center, yaw, obstacle: true }
    }

    const LEFT: [f64; 7] = [-0.8, 0.6, 0.0, -1.8, 0.0, 2.4, 0.785];
    const RIGHT: [f64; 7] = [0.8, 0.6, 0.0, -1.8, 0.0, 2.4, 0.785];

    /// name, world, start, goal: a block between two reaches over a table; a shelf of two boards
    /// and a can with the reaches on either side; the block world with a start 0.3 mm above a
    /// thin plate (near contact).
    fn fixtures() -> Vec<(&'static str, ArmWorld, Vec<f64>, Vec<f64>)> {
        let table = cuboid("table", [1.2, 1.0, 0.7], [0.4, 0.0, 0.35], 0.0);
        let block = cuboid("block", [0.1, 0.2, 0.3], [0.55, 0.0, 0.85], 0.0);
        let base = [0.0, 0.0, 0.7];
        let blocked =
            ArmWorld::new(robot(), &[table.clone(), block.clone()], base, 0.0, 0.02, 0.0).expect("block world");
        // A shelf: two boards and a back wall in front of the arm, a can on the lower board; the
        // goal reaches into it (found by a seeded search: the tool point inside, free).
        let shelf = vec![
            table.clone(),
            cuboid("board_low", [0.3, 0.5, 0.02], [0.65, 0.0, 0.9], 0.0),
            cuboid("board_high", [0.3, 0.5, 0.02], [0.65, 0.0, 1.3], 0.0),
            cuboid("back", [0.02, 0.5, 0.42], [0.81, 0.0, 1.1], 0.0),
            ObjectSpec {
                id: "can".into(),
                label: "can".into(),
                shape: ShapeSpec::Cylinder { radius: 0.04, height: 0.15 },
                center: [0.7, 0.15, 0.985],
                yaw: 0.0,
                obstacle: true,
            },
        ];
        let shelf = ArmWorld::new(robot(), &shelf, base, 0.0, 0.02, 0.0).expect("shelf world");
        let mut rng = Rng::new(12);
        let (lower, upper) = (shelf.lower().to_vec(), shelf.upper().to_vec());
        let into_shelf = (0..1_000_000)
            .map(|_| (0..7).map(|k| rng.range(lower[k], upper[k])).collect::<Vec<f64>>())
            .find(|q| {
                let ee = shelf.end_effector(q);
                (0.6..0.72).contains(&ee[0])
                    && ee[1].abs() < 0.1
                    && (1.05..1.2).contains(&ee[2])
                    && shelf.distances(q).iter().all(|(_, d)| *d > 0.01)
            })
            .expect("a configuration reaching into the shelf");
        // A plate 0.3 mm under the arm's lowest point at LEFT.
        let probe = ArmWorld::new(robot(), std::slice::from_ref(&table), base, 0.0, 0.02, 0.0).expect("probe");
        let hand = probe.model().collision_link_index("panda_hand").expect("hand");
        let mut poses = Vec::new();
        probe.model().collision_poses(probe.base(), &LEFT, &mut poses);
        let low = probe
            .model()
            .collision_links()
            .iter()
            .zip(poses)
            .skip(hand)
            .map(|(l, p)| l.shape.compute_aabb(&p))
            .min_by(|a, b| a.mins.z.total_cmp(&b.mins.z))
            .expect("links");
        let c = low.center();
        let plate = cuboid("plate", [0.12, 0.12, 0.004], [c.x, c.y, low.mins.z - 0.0003 - 0.002], 0.0);
        let near = ArmWorld::new(robot(), &[table, block, plate], base, 0.0, 0.02, 0.0).expect("near world");
        vec![
            ("block", blocked, LEFT.to_vec(), RIGHT.to_vec()),
            ("shelf", shelf, LEFT.to_vec(), into_shelf),
            ("near_contact", near, LEFT.to_vec(), RIGHT.to_vec()),
        ]
    }

    /// Every point of the path densified to [`RECHECK`] is free by the exact state check.
    fn recheck(name: &str, world: &ArmWorld, p: &[f64], start: &[f64], goal: &[f64]) {
        assert_eq!(&p[..7], start, "{name}: path does not start at the start");
        assert_eq!(&p[p.len() - 7..], goal, "{name}: path does not end at the goal");
        for q in path::densify(p, 7, RECHECK).chunks_exact(7) {
            assert!(world.is_free(q), "{name}: path point {q:?} is in collision: {:?}", world.collisions(q));
        }
    }

    fn birrt_settings() -> BiRrtSettings {
        BiRrtSettings { step_size: 0.4, shortcut_iterations: 20, ..Default::default() }
    }

    fn reduced_settings() -> BiRrtSettings {
        BiRrtSettings { reduce_vertices: true, shortcut_iterations: 0, ..birrt_settings() }
    }

    fn prm_settings() -> PrmSettings {
        PrmSettings { samples: 100, max_samples: 1600, shortcut_iterations: 20, ..Default::default() }
    }

    #[test]
    fn the_fixtures_are_what_they_claim() {
        for (name, world, start, goal) in fixtures() {
            assert!(world.is_free(&start) && world.is_free(&goal), "{name}");
            assert!(!world.is_free_motion(&start, &goal), "{name}: the straight line must be blocked");
            let line: Vec<f64> = [start.clone(), goal.clone()].concat();
            assert!(path::densify(&line, 7, RECHECK).chunks_exact(7).any(|q| !world.is_free(q)), "{name}");
        }
        let (_, near, start, _) = fixtures().remove(2);
        let d = near.distances(&start).into_iter().find(|(id, _)| id == "plate").expect("plate").1;
        assert!(d > 0.0 && d < 0.0005, "the near-contact start is {d} m from the plate");
    }

    #[test]
    fn every_planner_and_cost_gives_continuously_free_paths() {
        for (name, world, start, goal) in fixtures() {
            for seed in 0..3 {
                let b = birrt::plan(&world, &start, &goal, &birrt_settings(), seed, Stop::never());
                assert_eq!(b.status, PlanStatus::Solved, "birrt on {name}");
                recheck(name, &world, &b.path, &start, &goal);
                let raw = birrt::plan(
                    &world,
                    &start,
                    &goal,
                    &BiRrtSettings { smooth: false, ..birrt_settings() },
                    seed,
                    Stop::never(),
                );
                assert_eq!(raw.status, PlanStatus::Solved, "raw birrt on {name}");
                assert!(path::length(&raw.path, 7) >= b.cost - 1e-9, "smoothing never lengthens");
                recheck(name, &world, &raw.path, &start, &goal);
                // vertex reduction (the arm's default smoothing): the raw path's waypoints, some
                // left out, in order; never longer; free everywhere
                let reduced = birrt::plan(&world, &start, &goal, &reduced_settings(), seed, Stop::never());
                assert_eq!(reduced.status, PlanStatus::Solved, "reduced birrt on {name}");
                recheck(name, &world, &reduced.path, &start, &goal);
                assert!(reduced.cost <= path::length(&raw.path, 7) + 1e-9, "{name}: reduction lengthened the path");
                let raw_points: Vec<&[f64]> = raw.path.chunks_exact(7).collect();
                let mut at = 0;
                for q in reduced.path.chunks_exact(7) {
                    at += raw_points[at..].iter().position(|r| *r == q).expect("a reduced waypoint is a raw waypoint");
                }
                assert!(reduced.path.len() <= raw.path.len());
                for cost in PrmCost::ALL {
                    let r = prm::plan(&world, &start, &goal, cost, &prm_settings(), seed, Stop::never());
                    assert_eq!(r.status, PlanStatus::Solved, "prm {cost:?} on {name}");
                    recheck(name, &world, &r.path, &start, &goal);
                }
            }
        }
    }

    #[test]
    fn a_batch_delivers_every_candidate_deterministically() {
        for (name, world, start, goal) in fixtures() {
            let mut specs = vec![RunSpec::BiRrt(birrt_settings()); 4];
            specs.extend(vec![RunSpec::BiRrt(reduced_settings()); 4]);
            for i in 0..9 {
                specs.push(RunSpec::Prm(prm_settings(), PrmCost::ALL[i % 3]));
            }
            let one = run_batch(&world, &start, &goal, &specs, 7, Some(1), None, None).expect("batch");
            let two = run_batch(&world, &start, &goal, &specs, 7, Some(2), None, None).expect("batch");
            assert!(one.iter().all(|r| r.outcome.status == PlanStatus::Solved), "{name}: not every run solved");
            for (a, b) in one.iter().zip(&two) {
                assert_eq!(a.outcome.path, b.outcome.path, "{name}: run {} differs across thread counts", a.index);
                assert_eq!(a.seed, b.seed);
                recheck(name, &world, &a.outcome.path, &start, &goal);
            }
            // The PRM runs share a roadmap but not their paths: the costs shape them apart.
            let prm_paths: Vec<&Vec<f64>> = one[8..].iter().map(|r| &r.outcome.path).collect();
            for (i, p) in prm_paths.iter().enumerate() {
                assert!(prm_paths[i + 1..].iter().all(|q| q != p), "{name}: PRM run {i} repeats another");
            }
        }
    }

    /// Largest distance of a waypoint of `p` from the straight start–goal line (joint space).
    fn bulge(p: &[f64], start: &[f64], goal: &[f64]) -> f64 {
        let u: Vec<f64> = goal.iter().zip(start).map(|(g, s)| g - s).collect();
        let l2: f64 = u.iter().map(|x| x * x).sum();
        p.chunks_exact(7)
            .map(|q| {
                let t = q.iter().zip(start).zip(&u).map(|((x, s), d)| (x - s) * d).sum::<f64>() / l2;
                q.iter().zip(start).zip(&u).map(|((x, s), d)| (x - s - t * d).powi(2)).sum::<f64>().sqrt()
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn shaped_prm_costs_bend_the_arm_where_the_straight_motion_is_free() {
        // Over a bare table the straight motion LEFT -> RIGHT is free and a sparse roadmap's
        // cheapest path under any cost is that one edge; the shaped runs take their guide (the
        // curve as a polyline) instead: wavy and arched paths, free when re-checked densely.
        let table = cuboid("table", [1.2, 1.0, 0.7], [0.4, 0.0, 0.35], 0.0);
        let world = ArmWorld::new(robot(), &[table], [0.0, 0.0, 0.7], 0.0, 0.02, 0.0).expect("bare world");
        let (start, goal) = (LEFT.to_vec(), RIGHT.to_vec());
        assert!(world.is_free_motion(&start, &goal));
        let length = path::length(&[start.clone(), goal.clone()].concat(), 7);
        let mut bent = Vec::new();
        for seed in 0..8 {
            let s = prm::plan(&world, &start, &goal, PrmCost::Shortest, &prm_settings(), seed, Stop::never());
            assert_eq!(s.path.len(), 14, "shortest: the straight motion");
            for cost in [PrmCost::Sinusoidal, PrmCost::Circular] {
                let r = prm::plan(&world, &start, &goal, cost, &prm_settings(), seed, Stop::never());
                assert_eq!(r.status, PlanStatus::Solved, "{cost:?}");
                recheck("bare", &world, &r.path, &start, &goal);
                bent.push((cost, bulge(&r.path, &start, &goal) > 0.05 * length));
            }
        }
        // A guide through the table (a random bend direction in 7-D may lower the arm) or the
        // joint limits is refused: most are not.
        for cost in [PrmCost::Sinusoidal, PrmCost::Circular] {
            let n = bent.iter().filter(|(c, b)| *c == cost && *b).count();
            assert!(n >= 5, "{cost:?}: only {n} of 8 runs bend: {bent:?}");
        }
    }

    #[test]
    fn certified_motions_hold_under_dense_rechecks_at_random() {
        let (_, world, _, _) = fixtures().remove(1);
        let mut rng = Rng::new(5);
        let (lower, upper) = (world.lower().to_vec(), world.upper().to_vec());
        let (mut certified, mut refused) = (0, 0);
        while certified < 200 {
            let a: Vec<f64> = (0..7).map(|k| rng.range(lower[k], upper[k])).collect();
            if !world.is_free(&a) {
                continue;
            }
            let b: Vec<f64> = (0..7).map(|k| (a[k] + rng.range(-0.8, 0.8)).clamp(lower[k], upper[k])).collect();
            if world.is_free_motion(&a, &b) {
                certified += 1;
                let line: Vec<f64> = [a.clone(), b.clone()].concat();
                for q in path::densify(&line, 7, RECHECK / 2.0).chunks_exact(7) {
                    assert!(world.is_free(q), "certified {a:?} -> {b:?} collides at {q:?}");
                }
            } else {
                refused += 1;
            }
        }
        assert!(refused > 20, "the shelf should block some motions ({refused})");
    }
}

#[test]
fn a_prm_run_waits_for_the_batchs_seed_paths_off_its_own_clock() {
    // A roadmap whose first level (2 samples) cannot join the two rooms: the run needs the next
    // level, which waits for the seed paths. They come 150 ms later; the run's own 50 ms limit
    // does not count the wait, and it returns what it returns with the seeds known from the start.
    let (_, world, start, goal) = fixtures().remove(1);
    let settings = PrmSettings { samples: 2, time_limit: Some(Duration::from_millis(50)), ..Default::default() };
    let seed_path = birrt::plan(&world, &start, &goal, &BiRrtSettings::default(), 7, Stop::never());
    assert_eq!(seed_path.status, PlanStatus::Solved);
    let known = prm::Roadmap::new(&start, &goal, &settings, 3);
    known.offer_seed_paths(vec![seed_path.path.clone()]);
    let reference = prm::plan_on(&world, &known, PrmCost::Shortest, &settings, 11, Stop::never());
    assert_eq!(reference.status, PlanStatus::Solved);
    assert!(reference.iterations > 2, "the first level solved it: {} samples", reference.iterations);
    let later = prm::Roadmap::new(&start, &goal, &settings, 3).expecting_seed_paths();
    let waited = std::thread::scope(|s| {
        let run = s.spawn(|| prm::plan_on(&world, &later, PrmCost::Shortest, &settings, 11, Stop::never()));
        std::thread::sleep(Duration::from_millis(150));
        later.offer_seed_paths(vec![seed_path.path.clone()]);
        run.join().expect("run")
    });
    assert_eq!(waited.status, PlanStatus::Solved);
    assert_eq!(waited.path, reference.path);
    assert!(waited.seconds < 0.1, "the wait was counted: {} s", waited.seconds);
}

#[test]
fn a_panicking_run_fails_its_batch_without_hanging() {
    // The trail hook panics on every solved run. PRM runs that need a further level wait for the
    // seed paths the BiRRT runs give, with no time limit anywhere: they must not wait for the
    // runs that panicked for ever.
    let (_, world, start, goal) = fixtures().remove(1);
    let mut specs = vec![RunSpec::BiRrt(BiRrtSettings::default()); 3];
    let prm = PrmSettings { samples: 2, time_limit: None, ..Default::default() };
    specs.extend([RunSpec::Prm(prm.clone(), PrmCost::Shortest), RunSpec::Prm(prm, PrmCost::Circular)]);
    let hook = |_: &[f64]| -> Vec<f64> { panic!("a trail hook failed") };
    for threads in [1, 2, 3] {
        let t = std::time::Instant::now();
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            vlmplan_core::batch::run_batch_with(
                &world,
                &start,
                &goal,
                &specs,
                5,
                Some(threads),
                None,
                None,
                Some(&hook),
                None,
            )
        }));
        assert!(r.is_err(), "{threads} threads: the panic was lost");
        assert!(t.elapsed() < Duration::from_secs(20), "{threads} threads: {:?}", t.elapsed());
    }
}
