//! Profiling harness (not a benchmark of record): plans MotionBenchMaker problems dumped to a
//! plain text file and prints per-family medians. Usage:
//! `cargo run --release --example mbm_profile -- FILE [single|job|both] [threads]`.

use std::time::{Duration, Instant};

use vlmplan_core::batch::{run_batch, RunSpec};
use vlmplan_core::planner::birrt::{self, BiRrtSettings};
use vlmplan_core::planner::prm::{PrmCost, PrmSettings};
use vlmplan_core::planner::{PlanStatus, Stop};
use vlmplan_core::robot::ArmRobot;
use vlmplan_core::scene::{ObjectSpec, ShapeSpec};
use vlmplan_core::validity::Validator;
use vlmplan_core::world::ArmWorld;

struct Problem {
    family: String,
    index: usize,
    finger: f64,
    objects: Vec<ObjectSpec>,
    start: Vec<f64>,
    goal: Vec<f64>,
}

fn parse(text: &str) -> Vec<Problem> {
    let mut out = Vec::new();
    let mut lines = text.lines();
    while let Some(line) = lines.next() {
        let w: Vec<&str> = line.split_whitespace().collect();
        if w.first() != Some(&"problem") {
            continue;
        }
        let n: usize = w[3].parse().expect("count");
        let mut objects = Vec::new();
        for _ in 0..n {
            let t: Vec<&str> = lines.next().expect("object").split_whitespace().collect();
            let f = |i: usize| t[i].parse::<f64>().expect("number");
            let center = [f(3), f(4), f(5)];
            let yaw = f(6);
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
            objects.push(ObjectSpec { id: t[0].into(), label: t[0].into(), shape, center, yaw, obstacle: t[2] == "1" });
        }
        let vec = |l: &str| l.split_whitespace().skip(1).map(|x| x.parse::<f64>().expect("q")).collect::<Vec<f64>>();
        let start = vec(lines.next().expect("start"));
        let goal = vec(lines.next().expect("goal"));
        out.push(Problem {
            family: w[1].into(),
            index: w[2].parse().expect("index"),
            finger: w[4].parse().expect("finger"),
            objects,
            start,
            goal,
        });
    }
    out
}

thread_local! {
    static LEN: std::cell::RefCell<Vec<f64>> = const { std::cell::RefCell::new(Vec::new()) };
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let text = std::fs::read_to_string(&args[1]).expect("read");
    let mode = args.get(2).map_or("both", |s| s.as_str());
    let threads: usize = args.get(3).map_or(2, |s| s.parse().expect("threads"));
    let margin: f64 = std::env::var("MARGIN").ok().map_or(0.0, |s| s.parse().expect("margin"));
    let seeds: u64 = std::env::var("SEEDS").ok().map_or(3, |s| s.parse().expect("seeds"));
    let problems = parse(&text);
    let data = std::env::var("PYBULLET_DATA").expect("PYBULLET_DATA");
    let urdf = std::path::Path::new(&data).join("franka_panda").join("panda.urdf");
    let birrt_settings = BiRrtSettings {
        goal_bias: 0.0,
        max_iterations: std::env::var("ITERS").ok().map_or(20_000, |s| s.parse().expect("iterations")),
        time_limit: Some(Duration::from_secs(10)),
        smooth: std::env::var("SMOOTH").map_or(true, |s| s != "0"),
        shortcut_iterations: 0,
        reduce_vertices: true,
        step_size: std::env::var("STEP").ok().map_or(0.6, |s| s.parse().expect("step")),
    };
    let prm_settings = PrmSettings {
        samples: 100,
        k_neighbors: 10,
        max_samples: 1600,
        time_limit: Some(Duration::from_secs(10)),
        shortcut_iterations: 20,
    };
    let (nb, np) = match std::env::var("MIX").as_deref() {
        Ok("birrt") => (50, 0),
        Ok("prm") => (0, 50),
        _ => (25, 25),
    };
    let mut specs = vec![RunSpec::BiRrt(birrt_settings.clone()); nb];
    for i in 0..np {
        specs.push(RunSpec::Prm(prm_settings.clone(), PrmCost::ALL[i % 3]));
    }
    let mut fam = String::new();
    let (mut build, mut single, mut job, mut paths) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut fails = 0;
    let flush = |fam: &str,
                 build: &mut Vec<f64>,
                 single: &mut Vec<f64>,
                 job: &mut Vec<f64>,
                 paths: &mut Vec<f64>,
                 fails: &mut usize| {
        if !fam.is_empty() {
            println!(
                "{fam:18} build {:6.2} ms  single {:7.2} ms ({} plans, {} failed)  job {:8.1} ms  paths {:4.0} (min {:3.0})",
                median(std::mem::take(build)),
                median(single.clone()),
                single.len(),
                fails,
                median(std::mem::take(job)),
                median(paths.clone()),
                paths.iter().copied().fold(f64::INFINITY, f64::min),
            );
            single.clear();
            paths.clear();
            *fails = 0;
        }
    };
    for p in &problems {
        if p.family != fam {
            flush(&fam, &mut build, &mut single, &mut job, &mut paths, &mut fails);
            fam = p.family.clone();
        }
        let t = Instant::now();
        let robot = ArmRobot::panda_shared(&urdf, p.finger).expect("model");
        let world = ArmWorld::new(robot, &p.objects, [0.0, 0.0, 0.0], 0.0, 0.02, margin).expect("world");
        build.push(t.elapsed().as_secs_f64() * 1e3);
        if !(world.is_free(&p.start) && world.is_free(&p.goal)) {
            continue;
        }
        if std::env::var_os("ENDPOINTS").is_some() {
            for (what, q) in [("start", &p.start), ("goal", &p.goal)] {
                let mut d = world.distances(q);
                d.sort_by(|a, b| a.1.total_cmp(&b.1));
                println!(
                    "{} {} {what}: violation {:?} nearest {:?}",
                    p.family,
                    p.index,
                    world.margin_violation(q),
                    &d[..2.min(d.len())]
                );
            }
        }
        if mode == "single" || mode == "both" {
            for s in 0..seeds {
                let t = Instant::now();
                let r = birrt::plan(&world, &p.start, &p.goal, &birrt_settings, s, Stop::never());
                if r.status == PlanStatus::Solved {
                    single.push(t.elapsed().as_secs_f64() * 1e3);
                    LEN.with(|l| l.borrow_mut().push(r.cost));
                } else {
                    fails += 1;
                    eprintln!("{} {} seed {s}: {:?}", p.family, p.index, r.status);
                }
            }
        }
        if mode == "job" || mode == "both" {
            let t = Instant::now();
            let r = run_batch(&world, &p.start, &p.goal, &specs, 1, Some(threads), None, None).expect("batch");
            job.push(t.elapsed().as_secs_f64() * 1e3);
            paths.push(r.iter().filter(|x| x.outcome.status == PlanStatus::Solved).count() as f64);
        }
    }
    flush(&fam, &mut build, &mut single, &mut job, &mut paths, &mut fails);
    let lens = LEN.with(|l| l.borrow().clone());
    println!("total length of solved single plans {:.2} rad over {}", lens.iter().sum::<f64>(), lens.len());
}
