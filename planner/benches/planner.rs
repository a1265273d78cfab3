//! `cargo bench -p planner`: IK, planning and collision figures as
//! `name: value unit` lines.
//!
//! - IK, following TRAC-IK's protocol: 10,000 poses, each the FK of a joint
//!   vector drawn uniformly within the limits, solved from the mid-range seed
//!   with a 5 ms budget. A pose counts as solved only if FK of the answer is
//!   within 1e-5 m / 1e-5 rad of it and the answer is within the limits.
//! - Planning on a tabletop world (the arm on a large table, a two-board
//!   shelf, four boxes around the arm): 100 seeded pairs of valid start and
//!   goal configurations, each joint within ±π.
//! - Collision: full self + world checks of collision-free configurations
//!   (the worst case: no early exit), per second: the best of ten 0.2 s
//!   windows, and the mean over them.

#![allow(missing_docs, clippy::unwrap_used)]

use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use planner::*;
use robot_interface::SplitMix64;

fn urdf(arm: &str) -> std::path::PathBuf {
    backend_sim::assets_dir().join(format!("arms/{arm}/{arm}.urdf"))
}

fn sample(lo: &[f64], hi: &[f64], rng: &mut SplitMix64) -> Vec<f64> {
    lo.iter().zip(hi).map(|(l, h)| rng.range(*l, *h)).collect()
}

fn ik_bench(name: &str, chain: &Chain, solver: &dyn IkSolver) {
    let (lo, hi) = chain.limits();
    let seed: Vec<f64> = lo.iter().zip(&hi).map(|(l, h)| 0.5 * (l + h)).collect();
    let mut rng = SplitMix64::new(2024);
    let n = 10_000;
    let targets: Vec<Isometry3<f64>> = (0..n)
        .map(|_| chain.forward(&sample(&lo, &hi, &mut rng)))
        .collect();
    let mut solved = 0;
    let mut total = Duration::ZERO;
    for t in &targets {
        let start = Instant::now();
        let r = solver.solve_nearest(t, &seed);
        total += start.elapsed();
        if let Ok(q) = r {
            let e = planner::ik::pose_error(t, &chain.forward(&q));
            if e.fixed_rows::<3>(0).norm() <= 1e-5
                && e.fixed_rows::<3>(3).norm() <= 1e-5
                && chain.within_limits(&q)
            {
                solved += 1;
            }
        }
    }
    println!(
        "ik.{name}.solve_rate: {:.2} %",
        100.0 * solved as f64 / n as f64
    );
    println!(
        "ik.{name}.mean_us: {:.2} us",
        total.as_secs_f64() * 1e6 / n as f64
    );
}

fn tabletop_world() -> World {
    let mut w = World::new();
    w.add_box(
        "table",
        [1.2, 1.4, 0.04],
        Isometry3::translation(0.4, 0.0, -0.02),
    );
    // A two-board shelf at the back left.
    w.add_box(
        "shelf_low",
        [0.3, 0.6, 0.02],
        Isometry3::translation(0.1, 0.65, 0.35),
    );
    w.add_box(
        "shelf_high",
        [0.3, 0.6, 0.02],
        Isometry3::translation(0.1, 0.65, 0.70),
    );
    w.add_box(
        "shelf_side",
        [0.3, 0.02, 0.72],
        Isometry3::translation(0.1, 0.95, 0.36),
    );
    // Four boxes around the arm.
    w.add_box(
        "box_front",
        [0.12, 0.12, 0.25],
        Isometry3::translation(0.55, 0.0, 0.125),
    );
    w.add_box(
        "box_right",
        [0.15, 0.1, 0.2],
        Isometry3::translation(0.2, -0.5, 0.1),
    );
    w.add_box(
        "box_back",
        [0.1, 0.2, 0.3],
        Isometry3::translation(-0.45, 0.1, 0.15),
    );
    w.add_box(
        "box_left",
        [0.1, 0.1, 0.4],
        Isometry3::translation(0.5, 0.45, 0.2),
    );
    w
}

fn main() {
    // IK.
    let ur = Chain::from_urdf_file(urdf("ur5e"), "base_link", "tool0").unwrap();
    let analytic = AnalyticUr::new(UrGeometry::UR5E, &ur).unwrap();
    ik_bench("ur5e.analytic", &ur, &analytic);
    ik_bench("ur5e.numeric", &ur, &NumericIk::new(ur.clone()));
    match Chain::from_urdf_file(urdf("panda"), "panda_link0", "tool0") {
        Ok(panda) => ik_bench("panda.numeric", &panda, &NumericIk::new(panda.clone())),
        Err(e) => eprintln!("ik.panda.numeric: error: {e}"),
    }

    // Planning.
    let chain = Chain::from_urdf_file(urdf("ur5e"), "base_link", "tcp").unwrap();
    let model = CollisionModel::from_urdf_file(urdf("ur5e"), &chain).unwrap();
    let world = tabletop_world();
    let (lo, hi) = chain.limits();
    let mut lo: Vec<f64> = lo.iter().map(|v| v.max(-std::f64::consts::PI)).collect();
    let mut hi: Vec<f64> = hi.iter().map(|v| v.min(std::f64::consts::PI)).collect();
    // Shoulder lift within [-π, 0]: the upper arm above the table. Valid
    // configurations with it near +π (lying flat the other way round) are a
    // separate component of free space: reaching the rest from there would
    // take the joint through the table, so no planner can connect them.
    lo[1] = -std::f64::consts::PI;
    hi[1] = 0.0;
    let mut rng = SplitMix64::new(7);
    let mut scratch = Scratch::default();
    let mut valid = || loop {
        let q = sample(&lo, &hi, &mut rng);
        if model.is_valid(&q, &world, &mut scratch) {
            return q;
        }
    };
    let pairs: Vec<(Vec<f64>, Vec<f64>)> = (0..100).map(|_| (valid(), valid())).collect();
    let configs: Vec<Vec<f64>> = (0..1000).map(|_| valid()).collect();
    let mut times = Vec::new();
    let mut ok = 0;
    for (i, (a, b)) in pairs.iter().enumerate() {
        let planner = Planner::new(
            model.clone(),
            world.clone(),
            PlannerConfig {
                seed: i as u64 + 1,
                budget: Duration::from_secs(2),
                ..PlannerConfig::default()
            },
        );
        let start = Instant::now();
        let r = planner.plan(a, b);
        times.push(start.elapsed().as_secs_f64() * 1e3);
        if let Ok(path) = r
            && path.windows(2).all(|w| planner.segment_valid(&w[0], &w[1]))
        {
            ok += 1;
        }
    }
    times.sort_by(f64::total_cmp);
    println!("plan.tabletop.success_rate: {:.1} %", ok as f64);
    println!("plan.tabletop.median_ms: {:.3} ms", times[times.len() / 2]);
    println!(
        "plan.tabletop.p95_ms: {:.3} ms",
        times[times.len() * 95 / 100]
    );

    // Collision checks: ten windows of 0.2 s; the figure is the best window
    // (this runs on shared, noisy machines: the best window is the one the
    // neighbours disturbed least), the mean over all windows is printed too.
    let mut s = Scratch::default();
    let (mut best, mut total_checks, mut total_time) = (0.0f64, 0u64, 0.0f64);
    for _ in 0..10 {
        let start = Instant::now();
        let mut checks = 0u64;
        while start.elapsed() < Duration::from_millis(200) {
            for q in &configs {
                std::hint::black_box(model.is_valid(q, &world, &mut s));
            }
            checks += configs.len() as u64;
        }
        let t = start.elapsed().as_secs_f64();
        best = best.max(checks as f64 / t);
        total_checks += checks;
        total_time += t;
    }
    println!("collision.checks_per_s: {best:.0} checks/s");
    println!(
        "collision.checks_per_s_mean: {:.0} checks/s",
        total_checks as f64 / total_time
    );
    println!("collision.self_pairs: {} pairs", model.self_pair_count());
}
