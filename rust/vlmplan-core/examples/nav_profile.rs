//! Profiling harness (not a benchmark of record): the default 50-candidate navigation job on a
//! floor plan dumped to plain text, repeated. Usage:
//! `cargo run --release --example nav_profile -- FILE [mix|birrt|prm] [repeats] [threads]`.

use std::time::{Duration, Instant};

use vlmplan_core::batch::{run_batch, RunSpec};
use vlmplan_core::planner::birrt::BiRrtSettings;
use vlmplan_core::planner::prm::{PrmCost, PrmSettings};
use vlmplan_core::planner::PlanStatus;
use vlmplan_core::scene::{ObjectSpec, ShapeSpec};
use vlmplan_core::world::NavWorld;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let text = std::fs::read_to_string(&args[1]).expect("read");
    let mode = args.get(2).map_or("mix", |s| s.as_str());
    let repeats: u64 = args.get(3).map_or(100, |s| s.parse().expect("repeats"));
    let threads: usize = args.get(4).map_or(1, |s| s.parse().expect("threads"));
    let mut lines = text.lines();
    let head: Vec<f64> =
        lines.next().expect("header").split_whitespace().skip(1).map(|x| x.parse().expect("number")).collect();
    let mut objects = Vec::new();
    for _ in 0..head[5] as usize {
        let t: Vec<&str> = lines.next().expect("object").split_whitespace().collect();
        let f = |i: usize| t[i].parse::<f64>().expect("number");
        let np: usize = t[7].parse().expect("np");
        let params: Vec<f64> = (0..np).map(|i| f(8 + i)).collect();
        let nv: usize = t[8 + np].parse().expect("nv");
        let verts: Vec<[f64; 3]> =
            (0..nv).map(|i| [f(9 + np + 3 * i), f(10 + np + 3 * i), f(11 + np + 3 * i)]).collect();
        let shape = match t[1] {
            "box" => ShapeSpec::Box { size: [params[0], params[1], params[2]] },
            "cylinder" => ShapeSpec::Cylinder { radius: params[0], height: params[1] },
            "sphere" => ShapeSpec::Sphere { radius: params[0] },
            _ => ShapeSpec::ConvexMesh { vertices: verts },
        };
        objects.push(ObjectSpec {
            id: t[0].into(),
            label: t[0].into(),
            shape,
            center: [f(3), f(4), f(5)],
            yaw: f(6),
            obstacle: t[2] == "1",
        });
    }
    let vec = |l: &str| l.split_whitespace().skip(1).map(|x| x.parse::<f64>().expect("q")).collect::<Vec<f64>>();
    let start = vec(lines.next().expect("start"));
    let goal = vec(lines.next().expect("goal"));
    let world = NavWorld::new(&objects, ([head[0], head[1]], [head[2], head[3]]), head[4]).expect("world");
    let birrt = BiRrtSettings {
        step_size: 0.5,
        goal_bias: 0.05,
        max_iterations: 20_000,
        time_limit: Some(Duration::from_secs(5)),
        smooth: true,
        shortcut_iterations: 60,
        reduce_vertices: false,
    };
    let prm = PrmSettings {
        samples: 200,
        k_neighbors: 10,
        max_samples: 3200,
        time_limit: Some(Duration::from_secs(5)),
        shortcut_iterations: 80,
    };
    let (nb, np) = match mode {
        "birrt" => (50, 0),
        "prm" => (0, 50),
        _ => (25, 25),
    };
    let mut specs = vec![RunSpec::BiRrt(birrt); nb];
    for i in 0..np {
        specs.push(RunSpec::Prm(prm.clone(), PrmCost::ALL[i % 3]));
    }
    let mut times = Vec::new();
    let mut solved = usize::MAX;
    for seed in 0..repeats {
        let t = Instant::now();
        let r = run_batch(&world, &start, &goal, &specs, seed, Some(threads), None, None).expect("batch");
        times.push(t.elapsed().as_secs_f64() * 1e3);
        solved = solved.min(r.iter().filter(|x| x.outcome.status == PlanStatus::Solved).count());
    }
    times.sort_by(f64::total_cmp);
    println!("{mode}: median {:.2} ms, min {:.2} ms, fewest solved {solved}/50", times[times.len() / 2], times[0]);
}
