//! `itd3-train`: the trainer's command line.

fn main() {
    println!("itd3-train: trainer not built yet; the itd3-core contract is ready.");
}
