//! The flagship scenarios end to end on the simulator, a few seeds (the
//! benchmark runs 50).

#![cfg(feature = "sim")]
#![allow(clippy::unwrap_used)]

#[tokio::test(start_paused = true)]
async fn pick_and_place_moves_the_cubes_into_their_regions() {
    for seed in [1, 2] {
        let run = armkit::scenarios::pick_place(Some(seed)).await.unwrap();
        assert!(
            run.success,
            "seed {seed}: {} (report: {:?})",
            run.detail, run.report.failure
        );
    }
}

#[tokio::test(start_paused = true)]
async fn dishwashing_puts_every_bowl_in_the_rack() {
    let run = armkit::scenarios::dishwashing(Some(3)).await.unwrap();
    assert!(
        run.success,
        "{} (report: {:?})",
        run.detail, run.report.failure
    );
    // Every bowl went through the sink: three wash steps succeeded.
    let washed = run
        .report
        .steps
        .iter()
        .filter(|s| {
            s.name.starts_with("wash bowl") && s.outcome == scheduler::StepOutcome::Succeeded
        })
        .count();
    assert_eq!(washed, 3);
}

#[tokio::test(start_paused = true)]
async fn cat_litter_gets_every_clump_into_the_bin() {
    let run = armkit::scenarios::cat_litter(Some(1)).await.unwrap();
    assert!(
        run.success,
        "{} (report: {:?})",
        run.detail, run.report.failure
    );
    // The scoop was put back where it stood, and let go of.
    let last: Vec<_> = run
        .report
        .steps
        .iter()
        .rev()
        .take(3)
        .map(|s| s.name.as_str())
        .collect();
    assert_eq!(
        last,
        ["home at the end", "retreat from scoop", "put scoop away"]
    );
}
