//! Benchmark of the serial backend (filled in below).
fn main() {}
