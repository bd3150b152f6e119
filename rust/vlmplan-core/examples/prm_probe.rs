use std::time::Instant;
use vlmplan_core::planner::prm::{self, PrmCost, PrmSettings};
use vlmplan_core::planner::Stop;
use vlmplan_core::scene::{ObjectSpec, ShapeSpec};
use vlmplan_core::world::NavWorld;
fn main() {
    let o = |id: &str, shape, c: [f64; 3]| ObjectSpec { id: id.into(), label: id.into(), shape, center: c, yaw: 0.0, obstacle: true };
    let w = NavWorld::new(&[o("table", ShapeSpec::Box { size: [1.6, 0.9, 0.8] }, [5.0, 4.0, 0.4]), o("column", ShapeSpec::Cylinder { radius: 0.25, height: 2.5 }, [2.0, 6.0, 1.25]), o("ball", ShapeSpec::Sphere { radius: 0.3 }, [7.0, 2.0, 0.3])], ([0.0, 0.0], [10.0, 8.0]), 0.3).unwrap();
    for samples in [300usize, 150] {
        for cost in PrmCost::ALL {
            let t = Instant::now();
            for s in 0..200 { prm::plan(&w, &[1.0, 1.0], &[9.0, 7.0], cost, &PrmSettings { samples, shortcut_iterations: std::env::var("SC").map_or(0, |s| s.parse().unwrap()), ..Default::default() }, s, Stop::never()); }
            println!("{samples} {cost:?} {:.1} us", t.elapsed().as_secs_f64() * 1e6 / 200.0);
        }
    }
}
