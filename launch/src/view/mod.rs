//! `mrta view` (and `mrta run --view`): one self-contained HTML file that shows an episode. The
//! result's decision log is replayed through the world of SPEC 2 ([`replay`]), the legs and
//! deliveries it implies are written compactly as JSON inside the page ([`encode`]), and the
//! page's own script (`viewer.js`) draws them on a canvas. Nothing is loaded from anywhere:
//! the data, the style and the script are inline. What the page shows: docs/view.md.

pub mod replay;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use mrta_common::files::{read_bounded_string, read_scenario, write_atomic};
use mrta_common::markup::{esc, json_for_script, page};
use mrta_common::result::RunResult;
use mrta_common::Scenario;

pub use replay::{replay, Replay, ReplayError};

/// Size cap of a result file read by `mrta view` (256 MiB: about 2.5 million decisions as
/// `mrta run` writes them).
pub const RESULT_FILE_MAX: u64 = 256 << 20;

/// The version of the data the page holds (`v` in docs/view.md).
pub const DATA_VERSION: u32 = 1;

/// The map's side on the page, CSS pixels, and its margin: the depot and every task lie in
/// the square `MAP_MARGIN..MAP_SIDE - MAP_MARGIN` (docs/view.md, "Where things are drawn").
pub const MAP_SIDE: f64 = 640.0;
pub const MAP_MARGIN: f64 = 32.0;

const SCRIPT: &str = include_str!("viewer.js");
const STYLE: &str = include_str!("viewer.css");

#[derive(Debug, Args)]
pub struct ViewArgs {
    /// The scenario file the episode ran on (JSON, docs/spec.md section 1).
    #[arg(long)]
    pub scenario: PathBuf,
    /// The result file of the episode (JSON, docs/spec.md section 5); refused unless its
    /// decisions replay on the scenario.
    #[arg(long)]
    pub result: PathBuf,
    /// The page to write (HTML, one file, loads nothing). Written whole or not at all.
    #[arg(long)]
    pub out: PathBuf,
    /// Print nothing.
    #[arg(long, short)]
    pub quiet: bool,
}

/// The result file (its `failures`, SPEC 7.3, included).
fn read_result(path: &Path) -> anyhow::Result<RunResult> {
    let text = read_bounded_string(path, RESULT_FILE_MAX, "result file")?;
    serde_json::from_str(&text)
        .with_context(|| format!("result file {} is not valid", path.display()))
}

/// `mrta view`.
pub fn run(args: &ViewArgs) -> anyhow::Result<()> {
    let scenario = read_scenario(&args.scenario)?;
    let result = read_result(&args.result)?;
    let labels = Labels {
        scenario: args.scenario.display().to_string(),
        result: args.result.display().to_string(),
    };
    let html = episode_page(&scenario, &result, &labels).with_context(|| {
        format!(
            "result file {} cannot be shown with scenario file {}",
            args.result.display(),
            args.scenario.display()
        )
    })?;
    write_page(&args.out, &html, &result, args.quiet)
}

/// `mrta run --view`: the page of the episode just run (on the scenario as run).
pub fn page_for_run(
    scenario: &Scenario,
    result: &RunResult,
    labels: &Labels,
) -> anyhow::Result<String> {
    episode_page(scenario, result, labels)
        .context("the episode just run does not replay (a bug: please report it)")
}

fn write_page(out: &Path, html: &str, result: &RunResult, quiet: bool) -> anyhow::Result<()> {
    write_atomic(out, html)?;
    if !quiet {
        println!(
            "episode viewer written to {} ({} tasks, {} decisions, {} KB)",
            out.display(),
            result.tasks_total,
            result.decisions.len(),
            html.len().div_ceil(1000)
        );
    }
    Ok(())
}

/// Where the episode came from, as the page names it.
#[derive(Clone, Debug)]
pub struct Labels {
    pub scenario: String,
    pub result: String,
}

/// The page: replays the episode, refusing a result that does not belong to the scenario.
pub fn episode_page(
    scenario: &Scenario,
    result: &RunResult,
    labels: &Labels,
) -> Result<String, ReplayError> {
    let rep = replay(scenario, result)?;
    Ok(page_of(scenario, result, &rep, labels))
}

/// The page of a replayed episode.
pub fn page_of(scenario: &Scenario, result: &RunResult, rep: &Replay, labels: &Labels) -> String {
    let data = encode(scenario, result, rep, labels);
    let title = format!(
        "mrta episode: {} tasks, {} robots, {} decisions",
        scenario.num_tasks(),
        scenario.robots.count,
        result.decisions.len()
    );
    let body = format!(
        "{}<script type=\"application/json\" id=\"episode\">{}</script>\n",
        BODY.replace("{title}", &esc(&title)),
        json_for_script(&data)
    );
    page(&title, STYLE, &body, Some(SCRIPT))
}

/// The page's markup: the map, the timeline under it, the panel beside it. The script fills them.
const BODY: &str = r#"<canvas id="map"></canvas>
<div id="bar">
<button id="play" type="button">play</button>
<button id="prev" type="button" title="the previous decision (left arrow)">&lt; decision</button>
<button id="next" type="button" title="the next decision (right arrow)">decision &gt;</button>
<label>speed <select id="speed"></select></label>
<label id="circleslabel"><input id="circles" type="checkbox" checked="checked"/> range circles</label>
<input id="slider" type="range" min="0" max="1" step="any" value="0"/>
<span id="clock"></span>
<div id="event"></div>
</div>
<div id="side">
<h1>{title}</h1>
<p id="meta"></p>
<p id="status"></p>
<div class="legend"><span class="sw open"></span>open <span class="sw partly"></span>partly served <span class="sw done"></span>done <span class="sw missed"></span>missed <span class="sw depot"></span>depot <span class="sw robot"></span>robot</div>
<h2>Tasks done and missed over time</h2>
<canvas id="chart" width="360" height="120"></canvas>
<h2>Robots: payload <span class="sw payload"></span> and range <span class="sw range"></span></h2>
<canvas id="fleet" width="360" height="120"></canvas>
<h2>History <small>(click a task, a robot, or a robot's row)</small></h2>
<div id="info">Nothing selected.</div>
</div>
<div id="tip"></div>
<noscript><p>This page draws the episode with JavaScript, which is off.</p></noscript>
"#;

/// `x` with at most `decimals` decimals, trailing zeros dropped (`12.5`, `3`, `-0.25`).
fn num(out: &mut String, x: f64, decimals: usize) {
    let s = format!("{x:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s.as_str()
    };
    out.push_str(if s == "-0" { "0" } else { s });
}

/// A flat JSON array of numbers.
fn array(out: &mut String, key: &str, values: impl IntoIterator<Item = (f64, usize)>) {
    let _ = write!(out, "\"{key}\":[");
    for (n, (x, decimals)) in values.into_iter().enumerate() {
        if n > 0 {
            out.push(',');
        }
        num(out, x, decimals);
    }
    out.push_str("],");
}

/// Decimals kept: positions 4 (0.1 m at km scale), times 2 (10 ms).
const POS: usize = 4;
const TIME: usize = 2;

/// The page's data (docs/view.md, "The data"): flat arrays of rounded numbers, a few hundred
/// KB for a 500 x 120 episode.
pub fn encode(scenario: &Scenario, result: &RunResult, rep: &Replay, labels: &Labels) -> String {
    let mut out = String::from("{");
    let _ = write!(
        out,
        "\"v\":{DATA_VERSION},\"map\":[{MAP_SIDE},{MAP_MARGIN}],"
    );
    let text = |s: &str| serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into());
    let p = &result.produced_by;
    let policy = match p.policies.first() {
        Some(first) if p.policies.iter().all(|q| q == first) => first.clone(),
        Some(_) => format!("{} policies", p.policies.len()),
        None => "-".into(),
    };
    let _ = write!(
        out,
        "\"scenario\":{},\"result\":{},\"producer\":{},\"engine\":{},\"policy\":{},\"seed\":{},",
        text(&labels.scenario),
        text(&labels.result),
        text(&p.producer),
        text(&p.engine),
        text(&policy),
        p.seed
    );
    let r = &scenario.robots;
    array(&mut out, "depot", scenario.depot.iter().map(|&c| (c, POS)));
    array(
        &mut out,
        "robots",
        [
            (f64::from(r.count), 0),
            (r.speed, 6),
            (r.max_range, POS),
            (f64::from(r.capacity), 0),
        ],
    );
    // A mixed fleet (SPEC 7.1): 3 per robot; empty for a homogeneous team.
    let mixed = if r.overrides.is_empty() {
        Vec::new()
    } else {
        r.values()
    };
    array(
        &mut out,
        "rv",
        mixed
            .iter()
            .flat_map(|v| [(v.speed, 6), (v.max_range, POS), (f64::from(v.capacity), 0)]),
    );
    // Release times (SPEC 7.2): one per task when some task is released late; else empty.
    let releases = scenario.has_releases();
    array(
        &mut out,
        "rel",
        scenario
            .tasks
            .iter()
            .filter(|_| releases)
            .map(|t| (t.release, TIME)),
    );
    out.push_str("\"comm\":");
    match rep.comm_range {
        Some(c) => num(&mut out, c, POS),
        None => out.push_str("null"),
    }
    out.push_str(",\"end\":");
    num(&mut out, result.end_time, TIME);
    out.push_str(",\"done\":");
    num(&mut out, result.tasks_done as f64, 0);
    out.push(',');
    array(
        &mut out,
        "tasks",
        scenario.tasks.iter().flat_map(|t| {
            [
                (t.x, POS),
                (t.y, POS),
                (f64::from(t.demand), 0),
                (t.deadline, TIME),
            ]
        }),
    );
    array(
        &mut out,
        "dec",
        result.decisions.iter().flat_map(|d| {
            let code = match (d.action.as_str(), d.task) {
                ("task", Some(i)) => f64::from(i),
                ("depot", _) => 0.0,
                ("wait", _) => -1.0,
                _ => -2.0,
            };
            [(d.time, TIME), (f64::from(d.robot), 0), (code, 0)]
        }),
    );
    array(
        &mut out,
        "arr",
        rep.legs
            .iter()
            .flat_map(|l| [(l.arrival, TIME), (l.delivered.map_or(-1.0, f64::from), 0)]),
    );
    let _ = write!(out, "\"peers\":\"{}\",", peer_bits(&rep.peers, r.count));
    array(
        &mut out,
        "fail",
        rep.failures
            .iter()
            .flat_map(|&(k, t)| [(f64::from(k), 0), (t, TIME)]),
    );
    out.pop();
    out.push('}');
    out
}

/// The 64 digits of [`peer_bits`], in order (base64's alphabet: no character JSON escapes).
const DIGITS: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

/// Each decision's robots in range as a bit set of `robots` bits, 6 to a digit of [`DIGITS`]
/// (bit j of digit c is robot 6c + j), `ceil(robots / 6)` digits per decision, back to back:
/// 20 characters per decision at 120 robots however many are in range (docs/view.md).
fn peer_bits(peers: &[Vec<u32>], robots: u32) -> String {
    let width = robots.div_ceil(6) as usize;
    let mut out = String::with_capacity(peers.len() * width);
    let mut digits = vec![0u8; width];
    for p in peers {
        digits.fill(0);
        for &k in p {
            digits[k as usize / 6] |= 1 << (k % 6);
        }
        out.extend(digits.iter().map(|&d| char::from(DIGITS[usize::from(d)])));
    }
    out
}

/// Where the page draws a point of the scenario's plane on its map, in CSS pixels from the
/// map's top left corner: the bounding box of the depot and the tasks, scaled alike on both
/// axes to fit inside the margins and centred, y up (docs/view.md). The page's script computes
/// the same (`viewer.js`, `fit`); tests use this to know where the depot must be.
pub fn map_pixel(scenario: &Scenario, x: f64, y: f64) -> (f64, f64) {
    let points = scenario
        .tasks
        .iter()
        .map(|t| (t.x, t.y))
        .chain([(scenario.depot[0], scenario.depot[1])]);
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for (px, py) in points {
        x0 = x0.min(px);
        y0 = y0.min(py);
        x1 = x1.max(px);
        y1 = y1.max(py);
    }
    let span = (x1 - x0).max(y1 - y0);
    let span = if span > 0.0 { span } else { 1.0 };
    let inner = MAP_SIDE - 2.0 * MAP_MARGIN;
    let scale = inner / span;
    let ox = MAP_MARGIN + (inner - (x1 - x0) * scale) / 2.0;
    let oy = MAP_MARGIN + (inner - (y1 - y0) * scale) / 2.0;
    (ox + (x - x0) * scale, oy + (y1 - y) * scale)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mrta_common::decision::BuiltinPolicy;
    use mrta_common::preset::Preset;

    fn labels() -> Labels {
        Labels {
            scenario: "s.json".into(),
            result: "r.json".into(),
        }
    }

    #[test]
    fn peer_bits_pack_six_robots_to_a_digit() {
        let peers = vec![vec![], vec![0, 5, 6], vec![1, 11, 12]];
        assert_eq!(peer_bits(&peers, 13), "AAAhBACgB");
        assert_eq!(peer_bits(&[vec![0, 1, 2, 3, 4, 5]], 6), "/");
        assert_eq!(peer_bits(&[], 120), "");
    }

    #[test]
    fn numbers_are_rounded_and_trimmed() {
        let mut s = String::new();
        for (x, d) in [
            (12.5, 2),
            (3.0, 4),
            (-0.25, 2),
            (-0.0001, 2),
            (123.456789, 2),
        ] {
            num(&mut s, x, d);
            s.push(' ');
        }
        assert_eq!(s, "12.5 3 -0.25 0 123.46 ");
    }

    #[test]
    fn the_data_holds_every_task_decision_and_leg_and_parses() {
        let s = Preset::Capamtd.generate(25, 4, 2);
        let (r, _) = crate::run::run_local(&s, BuiltinPolicy::Expert, 2);
        let rep = replay(&s, &r).expect("replays");
        let data: serde_json::Value =
            serde_json::from_str(&encode(&s, &r, &rep, &labels())).expect("JSON");
        let len = |k: &str| data[k].as_array().expect(k).len();
        assert_eq!(data["v"], DATA_VERSION);
        assert_eq!(len("tasks"), 4 * 25);
        assert_eq!(len("dec"), 3 * r.decisions.len());
        assert_eq!(len("arr"), 2 * rep.legs.len());
        // The robots in range, decoded as the page decodes them, are the replay's.
        let bits = data["peers"].as_str().expect("peers").as_bytes();
        assert_eq!(bits.len(), r.decisions.len(), "4 robots: one digit each");
        assert!(rep.peers.iter().any(|p| !p.is_empty()));
        for (n, want) in rep.peers.iter().enumerate() {
            let d = DIGITS.iter().position(|&c| c == bits[n]).expect("a digit");
            let got: Vec<u32> = (0..4).filter(|k| d & (1 << k) != 0).collect();
            assert_eq!(&got, want, "decision {n}");
        }
        assert_eq!(data["comm"], 0.1);
        assert_eq!(data["done"], r.tasks_done);
        assert_eq!(data["policy"], "expert");
        // Task 1 as the scenario has it, rounded.
        let t = &s.tasks[0];
        let got: Vec<f64> = data["tasks"].as_array().expect("tasks")[..4]
            .iter()
            .map(|v| v.as_f64().expect("number"))
            .collect();
        assert!((got[0] - t.x).abs() <= 5e-5 && (got[1] - t.y).abs() <= 5e-5);
        assert_eq!(got[2], f64::from(t.demand));
        assert!((got[3] - t.deadline).abs() <= 5e-3);
        // The codes: task ids, 0 the depot, -1 wait, -2 retire, as the log says.
        let dec = data["dec"].as_array().expect("dec");
        for (n, d) in r.decisions.iter().enumerate() {
            let code = dec[3 * n + 2].as_i64().expect("code");
            let want = match d.action.as_str() {
                "task" => i64::from(d.task.expect("task")),
                "depot" => 0,
                "wait" => -1,
                _ => -2,
            };
            assert_eq!(code, want, "decision {n}");
        }
    }

    #[test]
    fn a_mixed_fleet_and_online_tasks_are_in_the_data() {
        let mut s = Preset::Bigcam.generate(30, 5, 4);
        let fleet: mrta_common::variant::Fleet = "3:speed=0.02,capacity=3;2:max_range=2"
            .parse()
            .expect("fleet");
        fleet.apply(&mut s).expect("applies");
        mrta_common::variant::release_online(&mut s, 0.5, 4);
        assert!(s.has_releases());
        let (r, _) = crate::run::run_local(&s, BuiltinPolicy::Expert, 4);
        let rep = replay(&s, &r).expect("a variant episode replays");
        let data: serde_json::Value =
            serde_json::from_str(&encode(&s, &r, &rep, &labels())).expect("JSON");
        let nums = |k: &str| -> Vec<f64> {
            data[k]
                .as_array()
                .expect(k)
                .iter()
                .map(|v| v.as_f64().expect("number"))
                .collect()
        };
        let rv = nums("rv");
        assert_eq!(rv.len(), 3 * 5);
        for (k, v) in s.robots.values().iter().enumerate() {
            assert_eq!(
                rv[3 * k..3 * k + 3],
                [v.speed, v.max_range, f64::from(v.capacity)],
                "robot {k}"
            );
        }
        assert_eq!(rv[..3], [0.02, 4.0, 3.0]);
        assert_eq!(rv[12..], [0.01, 2.0, 6.0]);
        let rel = nums("rel");
        assert_eq!(rel.len(), 30);
        for (t, got) in s.tasks.iter().zip(&rel) {
            assert!((got - t.release).abs() <= 5e-3);
        }
        assert_eq!(rel.iter().filter(|&&x| x > 0.0).count(), 15);
        // A plain scenario has neither.
        let plain = Preset::Bigcam.generate(10, 2, 1);
        let (r, _) = crate::run::run_local(&plain, BuiltinPolicy::Expert, 1);
        let rep = replay(&plain, &r).expect("replays");
        let data: serde_json::Value =
            serde_json::from_str(&encode(&plain, &r, &rep, &labels())).expect("JSON");
        assert_eq!(data["rv"], serde_json::json!([]));
        assert_eq!(data["rel"], serde_json::json!([]));
    }

    #[test]
    fn the_page_is_one_file_that_loads_nothing_and_names_its_sources() {
        let s = Preset::Bigcam.generate(12, 3, 1);
        let (r, _) = crate::run::run_local(&s, BuiltinPolicy::Expert, 1);
        let mut l = labels();
        l.scenario = "a </script> <b> & c.json".into();
        let html = episode_page(&s, &r, &l).expect("page");
        for bad in [
            "src=", "href=", "http:", "https:", "url(", "@import", "fetch(",
        ] {
            assert!(!html.contains(bad), "the page holds {bad}");
        }
        assert_eq!(html.matches("</script>").count(), 2, "data, then code");
        assert!(html.contains("a \\u003c/script\\u003e \\u003cb\\u003e \\u0026 c.json"));
        assert!(html.contains("<title>mrta episode: 12 tasks, 3 robots,"));
    }

    #[test]
    fn the_map_fits_the_scenario_inside_the_margins() {
        let s = Preset::Bigcam.generate(40, 3, 9);
        let mut corners = (MAP_SIDE, MAP_SIDE, 0.0f64, 0.0f64);
        for (x, y) in s
            .tasks
            .iter()
            .map(|t| (t.x, t.y))
            .chain([(s.depot[0], s.depot[1])])
        {
            let (px, py) = map_pixel(&s, x, y);
            corners = (
                corners.0.min(px),
                corners.1.min(py),
                corners.2.max(px),
                corners.3.max(py),
            );
        }
        let lo = MAP_MARGIN - 1e-9;
        let hi = MAP_SIDE - MAP_MARGIN + 1e-9;
        assert!(corners.0 >= lo && corners.1 >= lo && corners.2 <= hi && corners.3 <= hi);
        // The longer side fills the inner square.
        let filled = (corners.2 - corners.0).max(corners.3 - corners.1);
        assert!((filled - (MAP_SIDE - 2.0 * MAP_MARGIN)).abs() < 1e-9);
        // y goes up: a higher point is drawn nearer the top.
        assert!(map_pixel(&s, 0.5, 0.9).1 < map_pixel(&s, 0.5, 0.1).1);
    }
}
