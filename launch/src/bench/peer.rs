//! `mrta bench decision --peer`: the expert decision of numpy + scipy
//! (`bench/peers/decision_numpy.py`) on the same scenarios as ours, from the start of the
//! episode, when python3 with numpy and scipy is there.

use std::fmt::Write as _;
use std::path::Path;
use std::process::Command;

use super::episode::{scenario, DecisionRow};

/// The peer script, in the repository this program was built from.
pub const SCRIPT: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../bench/peers/decision_numpy.py"
);

/// The peer's decision median on `tasks` x `robots`, microseconds, or why there is none.
fn peer_us(tasks: usize, robots: u32, reps: usize) -> Result<f64, String> {
    if !Path::new(SCRIPT).is_file() {
        return Err(format!("no peer script at {SCRIPT}"));
    }
    let file = std::env::temp_dir().join(format!(
        "mrta-bench-peer-{}-{tasks}x{robots}.json",
        std::process::id()
    ));
    mrta_common::files::write_atomic(&file, scenario(tasks, robots).to_json())
        .map_err(|e| e.to_string())?;
    let out = Command::new("python3")
        .arg(SCRIPT)
        .arg(&file)
        .args(["--reps", &reps.to_string()])
        .output();
    let _ = std::fs::remove_file(&file);
    let out = out.map_err(|e| format!("cannot run python3: {e}"))?;
    let text = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or("no message");
        return Err(format!("the peer failed ({}): {last}", out.status));
    }
    decision_median(&text).ok_or_else(|| format!("unexpected peer output: {}", text.trim()))
}

/// The `decision median X us` of the peer's output.
fn decision_median(text: &str) -> Option<f64> {
    text.split("decision median ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|v| v.parse().ok())
}

/// Ours beside the peer's first decision: on that same state (robot 0 at t = 0, the
/// like-for-like figure), and the start-of-episode median with a matching (states with more
/// distinct rows, as the peers of robot 0 have chosen).
pub fn table(rows: &[DecisionRow], reps: usize) -> String {
    let mut s = String::from(
        "Expert decision against numpy + scipy (bench/peers/decision_numpy.py: vectorised weights, \
         linear_sum_assignment) on the first decision of the episode (robot 0 at t = 0, every robot \
         at the depot, every task open); ours on that state and, for scale, our median over the \
         start-of-episode states with a matching\n\n\
         | tasks x robots | numpy + scipy | ours, first decision | peer / ours | ours, start median with matching | peer / that |\n|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let first = r.first_s * 1e6;
        let ours = r.median_matching_s * 1e6;
        let (peer, ratio, ratio_median) = match peer_us(r.tasks, r.robots, reps) {
            Ok(p) => (
                format!("{p:.1} us"),
                format!("{:.1}x", p / first),
                format!("{:.1}x", p / ours),
            ),
            Err(e) => (format!("- ({e})"), "-".to_string(), "-".to_string()),
        };
        let _ = writeln!(
            s,
            "| {}x{} | {peer} | {first:.1} us | {ratio} | {ours:.1} us | {ratio_median} |",
            r.tasks, r.robots
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_peers_median_is_read_from_its_line() {
        let line = "120 x 500: weights median 1075.9 us, matching median 6289.4 us, \
                    decision median 7399.7 us\n";
        assert_eq!(decision_median(line), Some(7399.7));
        assert_eq!(decision_median("Traceback (most recent call last)"), None);
        assert!(Path::new(SCRIPT).is_file(), "{SCRIPT} is in the repository");
    }
}
