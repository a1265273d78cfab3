//! `cargo bench -p scheduler`: the flagship scenarios over 50 randomized
//! seeds each (object poses, masses, friction and colours within the scene
//! files' ranges), on the simulator with perception in the loop, printed as
//! `name: value unit` lines. Name scenarios after `--` to run only those.

#![allow(missing_docs)]

use std::future::Future;

use armkit::scenarios::{self, ScenarioRun};

/// Seeds per scenario: 50, or `ARMKIT_BENCH_SEEDS` for a quicker look.
fn seeds() -> u64 {
    std::env::var("ARMKIT_BENCH_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(50)
}

fn run<F, Fut>(name: &str, f: F) -> Option<Vec<ScenarioRun>>
where
    F: Fn(Option<u64>) -> Fut,
    Fut: Future<Output = armkit::Result<ScenarioRun>>,
{
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()
        .ok()?;
    let mut runs = Vec::new();
    for seed in 1..=seeds() {
        match rt.block_on(f(Some(seed))) {
            Ok(r) => {
                if !r.success {
                    eprintln!(
                        "{name} seed {seed}: failed: {}; {:?}",
                        r.detail, r.report.failure
                    );
                }
                runs.push(r);
            }
            Err(e) => {
                eprintln!("{name} seed {seed}: error: {e}");
                return None;
            }
        }
    }
    Some(runs)
}

/// The scenarios named on the command line (`cargo bench -p scheduler --
/// cat_litter`), or all of them.
fn wanted(name: &str) -> bool {
    let names: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    names.is_empty() || names.iter().any(|n| n == name)
}

fn rate(runs: &[ScenarioRun]) -> f64 {
    100.0 * runs.iter().filter(|r| r.success).count() as f64 / runs.len() as f64
}

fn main() {
    if wanted("dishwashing")
        && let Some(runs) = run("dishwashing", scenarios::dishwashing)
    {
        let sim: f64 = runs.iter().map(|r| r.sim_seconds).sum();
        let wall: f64 = runs.iter().map(|r| r.wall_seconds).sum();
        println!("task.dishwashing.success_rate: {:.1} %", rate(&runs));
        println!(
            "task.dishwashing.sim_seconds: {:.1} s",
            sim / runs.len() as f64
        );
        println!("task.dishwashing.realtime_factor: {:.1} x", sim / wall);
    }
    if wanted("cat_litter")
        && let Some(runs) = run("cat_litter", scenarios::cat_litter)
    {
        let sim: f64 = runs.iter().map(|r| r.sim_seconds).sum();
        let wall: f64 = runs.iter().map(|r| r.wall_seconds).sum();
        println!("task.cat_litter.success_rate: {:.1} %", rate(&runs));
        println!(
            "task.cat_litter.sim_seconds: {:.1} s",
            sim / runs.len() as f64
        );
        println!("task.cat_litter.realtime_factor: {:.1} x", sim / wall);
    }
    if wanted("pick_place")
        && let Some(runs) = run("pick_place", scenarios::pick_place)
    {
        println!("task.pick_place.success_rate: {:.1} %", rate(&runs));
    }
}
