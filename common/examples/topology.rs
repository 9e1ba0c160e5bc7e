//! CAPAM-TD's topological task graph timed on capamtd scenarios (the same table as `mrta bench
//! topology`, without building the whole `mrta` command in release):
//!
//!     cargo run --release -p mrta-common --example topology -- 50,100,250,500 6
//!
//! Arguments: task counts (comma-separated), scenarios per count.

use mrta_common::topology::bench;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let sizes: Vec<usize> = args
        .get(1)
        .map_or("50,100,250,500", String::as_str)
        .split(',')
        .map(|s| s.trim().parse().expect("a task count"))
        .collect();
    let scenarios = args.get(2).map_or(6, |s| s.parse().expect("scenarios"));
    println!("{}", bench::table(&bench::run(&sizes, scenarios)));
}
