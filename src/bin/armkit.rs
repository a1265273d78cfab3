//! The `armkit` command: run tasks on the simulator, write reports and MCAP
//! recordings, render scenes. See `armkit --help`.

fn main() {
    std::process::exit(armkit::cli::main());
}
