//! Dishwashing on the simulator, with perception in the loop: the arm finds
//! each bowl with its camera, carries it to the sink, washes it, and puts it
//! in the drying rack. Prints the steps and the outcome, and writes what the
//! camera saw at key moments (RGB, depth, segmentation PNGs) to
//! `out/dishwashing/`.
//!
//! ```sh
//! cargo run --release --example dishwashing -- [SEED]
//! ```

fn main() {
    std::process::exit(armkit::scenarios::run_example(
        "dishwashing",
        armkit::scenarios::dishwashing,
    ));
}
