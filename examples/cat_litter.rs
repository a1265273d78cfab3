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
    std::process::exit(armkit::scenarios::run_example(
        "cat_litter",
        armkit::scenarios::cat_litter,
    ));
}
