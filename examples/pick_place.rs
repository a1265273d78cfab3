//! Pick and place on the simulator, with perception in the loop: the arm
//! finds the red and the blue cube with its camera, picks each, and puts it
//! in its goal region. Prints the task's steps and the outcome, and writes
//! what the camera saw at key moments to `out/pick_place/`.
//!
//! ```sh
//! cargo run --release --example pick_place -- [SEED]
//! ```

fn main() {
    std::process::exit(armkit::scenarios::run_example(
        "pick_place",
        armkit::scenarios::pick_place,
    ));
}
