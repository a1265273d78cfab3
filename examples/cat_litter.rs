//! Cat litter on the simulator, with perception in the loop: the arm picks up
//! the scoop it finds with its camera, scoops each clump it sees out of the
//! litter box, dumps it in the bin, and puts the scoop back. Prints the steps
//! and the outcome, and writes what the
//! camera saw at key moments (RGB, depth, segmentation PNGs) to
//! `out/cat_litter/`.
//!
//! ```sh
//! cargo run --release --example cat_litter -- [SEED]
//! ```

fn main() {
    let seed = std::env::args().nth(1).and_then(|s| s.parse().ok());
    // A paused clock: streamed motions run as fast as the CPU allows, in
    // simulated time.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build();
    let code = match rt.map(|rt| rt.block_on(armkit::scenarios::cat_litter(seed))) {
        Ok(Ok(run)) => armkit::scenarios::print_run("cat_litter", &run),
        Ok(Err(e)) => {
            eprintln!("cat_litter: {e}");
            1
        }
        Err(e) => {
            eprintln!("cat_litter: cannot start a runtime: {e}");
            1
        }
    };
    std::process::exit(code);
}
