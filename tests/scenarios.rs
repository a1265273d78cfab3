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
    // The scoop was put back where it stood, and let go of; then the table
    // was checked for spilled clumps.
    let last: Vec<_> = run
        .report
        .steps
        .iter()
        .rev()
        .take(4)
        .map(|s| s.name.as_str())
        .collect();
    assert_eq!(
        last,
        [
            "home at the end",
            "pick up spilled clumps at the end",
            "retreat from scoop",
            "put scoop away"
        ]
    );
}

#[tokio::test(start_paused = true)]
async fn a_clump_spilled_on_the_table_is_picked_up_by_hand_into_the_bin() {
    // The shipped scene, with clump_4 on the table between the box and the
    // bin instead of in the litter.
    let scene = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/assets/scenes/cat_litter.toml"
    ))
    .unwrap();
    let spilled = scene.replace(
        "pose = { xyz = [0.63, -0.03, 0.059] }",
        "pose = { xyz = [0.60, 0.16, 0.009] }",
    );
    assert_ne!(scene, spilled, "clump_4's pose in the scene file changed");
    let path = std::env::temp_dir().join(format!("armkit-spilled-{}.toml", std::process::id()));
    std::fs::write(&path, spilled).unwrap();
    let run = armkit::scenarios::cat_litter_with(armkit::scenarios::ScenarioOptions {
        scene: Some(path.display().to_string()),
        ..Default::default()
    })
    .await
    .unwrap();
    let _ = std::fs::remove_file(&path);
    assert!(
        run.success,
        "{} (report: {:?})",
        run.detail, run.report.failure
    );
    assert!(run.detail.contains("clump_4 in bin"), "{}", run.detail);
}
