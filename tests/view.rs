//! `mrta view` and `mrta run --view`: the page is one file, the same from both commands, a
//! result of another scenario is refused; then the page in a real browser (headless
//! Chromium): it loads, says it is ready in its title, its own replay counts the tasks done
//! that the result file counts, and its screenshot shows the depot where the scenario puts it
//! and the tasks in the colours of their state. Without Chromium the browser test prints a
//! `SKIPPED:` line (`.ci/run` installs Chromium when it is missing).

mod support;

use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use mrta_common::env::Target;
use mrta_common::Scenario;
use mrta_launch::view::{map_pixel, page_of, replay, Labels};
use support::{mrta_bounded, ok, processes_with, read_result, wait_bounded_group};

/// Bound of one Chromium run.
const BROWSER_LIMIT: Duration = Duration::from_secs(90);
/// The browser window of the screenshots (CSS pixels, device scale 1).
const WINDOW: (u32, u32) = (1100, 800);

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// A capamtd scenario (comm range 0.1 km, so the page draws range circles and links), its
/// local result, and the page of `mrta view`; also checks `mrta run --view` writes the same.
struct Episode {
    dir: tempfile::TempDir,
    scenario: PathBuf,
    result: PathBuf,
    page: PathBuf,
}

fn episode(tasks: &str, robots: &str, variant: &[&str]) -> Episode {
    let dir = tempfile::tempdir().expect("temp dir");
    let scenario = dir.path().join("s.json");
    let result = dir.path().join("r.json");
    let page = dir.path().join("episode.html");
    let shortcut = dir.path().join("run-view.html");
    let generate = [
        "generate",
        "--preset",
        "capamtd",
        "--tasks",
        tasks,
        "--robots",
        robots,
        "--seed",
        "3",
        "--out",
        s(&scenario),
    ];
    ok(
        &mrta_bounded(&[&generate[..], variant].concat()),
        "mrta generate",
    );
    ok(
        &mrta_bounded(&[
            "run",
            "--scenario",
            s(&scenario),
            "--engine",
            "local",
            "--out",
            s(&result),
            "--view",
            s(&shortcut),
            "--quiet",
        ]),
        "mrta run --view",
    );
    let out = mrta_bounded(&[
        "view",
        "--scenario",
        s(&scenario),
        "--result",
        s(&result),
        "--out",
        s(&page),
    ]);
    ok(&out, "mrta view");
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains("episode viewer written to") && said.contains(" KB)"),
        "{said}"
    );
    let html = std::fs::read(&page).expect("page");
    assert_eq!(
        html,
        std::fs::read(&shortcut).expect("run --view page"),
        "mrta run --view writes the page mrta view writes"
    );
    Episode {
        dir,
        scenario,
        result,
        page,
    }
}

#[test]
fn the_page_is_one_file_and_a_foreign_result_is_refused() {
    let ep = episode("30", "5", &[]);
    let html = std::fs::read_to_string(&ep.page).expect("page");
    assert!(html.starts_with("<!DOCTYPE html>"));
    for bad in [
        "src=", "href=", "http:", "https:", "url(", "@import", "fetch(", "<link",
    ] {
        assert!(
            !html.contains(bad),
            "the page holds {bad}: it must load nothing"
        );
    }
    let result = read_result(&ep.result);
    assert!(html.contains(&format!(
        "mrta episode: 30 tasks, 5 robots, {} decisions",
        result.decisions.len()
    )));

    // Another scenario's result: refused, naming both files, and no page written.
    let other = ep.dir.path().join("other.json");
    ok(
        &mrta_bounded(&[
            "generate",
            "--preset",
            "capamtd",
            "--tasks",
            "30",
            "--robots",
            "5",
            "--seed",
            "4",
            "--out",
            s(&other),
        ]),
        "mrta generate",
    );
    let refused_page = ep.dir.path().join("refused.html");
    let out = mrta_bounded(&[
        "view",
        "--scenario",
        s(&other),
        "--result",
        s(&ep.result),
        "--out",
        s(&refused_page),
    ]);
    assert_eq!(out.status.code(), Some(1), "a foreign result is an error");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("not produced from this scenario")
            && err.contains("r.json")
            && err.contains("other.json"),
        "{err}"
    );
    assert!(!refused_page.exists(), "no page for a refused result");

    // Decisions edited by hand (same scenario, so the SHA-256 matches): the replay refuses.
    let text = std::fs::read_to_string(&ep.result).expect("result");
    let mut edited: serde_json::Value = serde_json::from_str(&text).expect("json");
    let decisions = edited["decisions"].as_array_mut().expect("decisions");
    decisions.truncate(decisions.len() - 1);
    let edited_path = ep.dir.path().join("edited.json");
    std::fs::write(&edited_path, edited.to_string()).expect("write");
    let out = mrta_bounded(&[
        "view",
        "--scenario",
        s(&ep.scenario),
        "--result",
        s(&edited_path),
        "--out",
        s(&refused_page),
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("the episode goes on"), "{err}");
    assert!(!refused_page.exists());
}

/// The Chromium to use: `MRTA_CHROMIUM`, else `/usr/bin/chromium`, else `chromium` on the
/// PATH; `None` if there is none.
fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("MRTA_CHROMIUM") {
        return Some(PathBuf::from(p)).filter(|p| p.is_file());
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::iter::once(PathBuf::from("/usr/bin"))
        .chain(std::env::split_paths(&path))
        .map(|d| d.join("chromium"))
        .find(|p| p.is_file())
}

/// A line on the real standard error, which the test harness does not capture: a skip must
/// be seen.
fn say(line: &str) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stderr().lock(), "{line}");
}

/// Runs headless Chromium on `url` with `extra` flags, in a fresh profile folder inside `dir`,
/// in its own process group, bounded (the whole group is killed when the wait ends, on
/// success, failure or timeout); checks that none of its processes is left and that the page
/// wrote nothing to its console (the viewer logs nothing: any line is an error or a warning).
fn browser(chrome: &Path, dir: &Path, extra: &[String], url: &str) -> Output {
    let profile = tempfile::tempdir_in(dir).expect("profile dir");
    let mut cmd = Command::new(chrome);
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        "--force-device-scale-factor=1",
        "--virtual-time-budget=5000",
        // The page's console messages on standard error, as `INFO:CONSOLE(..)` lines.
        "--enable-logging=stderr",
        "--v=0",
    ])
    .arg(format!("--user-data-dir={}", s(profile.path())))
    .args(extra)
    .arg(url)
    .stdin(Stdio::null())
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .process_group(0);
    let child = cmd.spawn().expect("chromium starts");
    let group = format!("-{}", child.id());
    let out = wait_bounded_group(child, BROWSER_LIMIT, "headless chromium");
    // Helpers that outlive the browser's main process (it exited): end them before any check.
    let _ = Command::new("kill")
        .args(["-9", "--", &group])
        .stderr(Stdio::null())
        .status();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "chromium failed: {stderr}");
    let console: Vec<&str> = stderr.lines().filter(|l| l.contains(":CONSOLE")).collect();
    assert!(
        console.is_empty(),
        "the page wrote to its console (a script error?):\n{}",
        console.join("\n")
    );
    // Its helper processes end with it (give them a moment).
    let needle = s(profile.path()).to_string();
    let deadline = Instant::now() + Duration::from_secs(10);
    while !processes_with(&needle).is_empty() {
        assert!(
            Instant::now() < deadline,
            "chromium processes left behind: {:?}",
            processes_with(&needle)
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    out
}

fn url(page: &Path, fragment: &str) -> String {
    let abs = std::fs::canonicalize(page).expect("page path");
    format!("file://{}#{fragment}", s(&abs))
}

/// The page's DOM after load, as Chromium serializes it.
fn dom(chrome: &Path, dir: &Path, page: &Path, fragment: &str) -> String {
    let out = browser(chrome, dir, &["--dump-dom".into()], &url(page, fragment));
    String::from_utf8(out.stdout).expect("utf-8 DOM")
}

/// The text of the element with this id in a serialized DOM.
fn text_of(dom: &str, id: &str) -> String {
    let open = format!("id=\"{id}\"");
    let at = dom
        .find(&open)
        .unwrap_or_else(|| panic!("no #{id} in the DOM"));
    let start = at + dom[at..].find('>').expect("tag end") + 1;
    let end = start + dom[start..].find('<').expect("element end");
    dom[start..end].to_string()
}

struct Image {
    width: u32,
    height: u32,
    rgb: Vec<[u8; 3]>,
}

impl Image {
    fn at(&self, x: f64, y: f64) -> [u8; 3] {
        let (x, y) = (x.round() as u32, y.round() as u32);
        assert!(
            x < self.width && y < self.height,
            "({x}, {y}) is off the image"
        );
        self.rgb[(y * self.width + x) as usize]
    }
}

fn screenshot(chrome: &Path, dir: &Path, page: &Path, fragment: &str, name: &str) -> Image {
    let png_path = dir.join(name);
    browser(
        chrome,
        dir,
        &[
            format!("--screenshot={}", s(&png_path)),
            format!("--window-size={},{}", WINDOW.0, WINDOW.1),
        ],
        &url(page, fragment),
    );
    let file = std::fs::File::open(&png_path).expect("screenshot written");
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size().expect("buffer size")];
    let info = reader.next_frame(&mut buf).expect("PNG pixels");
    let channels = match info.color_type {
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        other => panic!("unexpected screenshot colour type {other:?}"),
    };
    let rgb = buf[..info.line_size * info.height as usize]
        .chunks(info.line_size)
        .flat_map(|line| {
            line[..channels * info.width as usize]
                .chunks(channels)
                .map(|p| [p[0], p[1], p[2]])
        })
        .collect();
    Image {
        width: info.width,
        height: info.height,
        rgb,
    }
}

fn near(a: [u8; 3], hex: &str) -> bool {
    let c = u32::from_str_radix(hex.trim_start_matches('#'), 16).expect("colour");
    let want = [(c >> 16) as u8, (c >> 8) as u8, c as u8];
    a.iter().zip(want).all(|(&x, y)| x.abs_diff(y) <= 12)
}

const DEPOT: &str = "#7b2cbf";
const OPEN: &str = "#4e79a7";
const DONE: &str = "#59a14f";
const MISSED: &str = "#e15759";
const FAILED: &str = "#d00000";

/// The share of tasks whose centre pixel has the colour `colour_of(task index)`.
fn tasks_coloured(
    img: &Image,
    scenario: &Scenario,
    colour_of: impl Fn(usize) -> &'static str,
) -> f64 {
    let hits = scenario
        .tasks
        .iter()
        .enumerate()
        .filter(|(j, t)| {
            let (x, y) = map_pixel(scenario, t.x, t.y);
            near(img.at(x, y), colour_of(*j))
        })
        .count();
    hits as f64 / scenario.tasks.len() as f64
}

#[test]
fn the_page_draws_the_episode_in_headless_chromium() {
    let Some(chrome) = chromium() else {
        say(
            "SKIPPED: the episode viewer in a real browser: no Chromium (MRTA_CHROMIUM, \
             /usr/bin/chromium or on the PATH); install it with `apt-get install chromium` \
             (.ci/run does)",
        );
        return;
    };
    let started = Instant::now();
    let ep = episode("40", "6", &[]);
    let dir = ep.dir.path();
    let result = read_result(&ep.result);
    let scenario = Scenario::from_json(&std::fs::read_to_string(&ep.scenario).expect("scenario"))
        .expect("valid scenario");
    let want_title = format!(
        "ready: 40 tasks, 6 robots, {} decisions",
        result.decisions.len()
    );

    // After load and the first drawing the page names itself ready; at the end of the episode
    // its own replay counts the tasks the result file counts as done.
    let end = dom(&chrome, dir, &ep.page, "t=end");
    assert!(
        end.contains(&format!("<title>{want_title}</title>")),
        "the page did not get ready: {}",
        &end[..end.len().min(400)]
    );
    let status = text_of(&end, "status");
    assert!(
        status.starts_with(&format!("done {}/40 ", result.tasks_done)),
        "{status} (the result says {} done)",
        result.tasks_done
    );
    let missed = 40 - result.tasks_done;
    assert!(status.contains(&format!("missed {missed} ")), "{status}");
    let start = dom(&chrome, dir, &ep.page, "t=0");
    let status = text_of(&start, "status");
    assert!(
        status.starts_with("done 0/40 · partly served 0 · open 40 · missed 0"),
        "{status}"
    );
    // The robots in range the page names at an event are the replay's: the decision with the
    // most of them (the last at its time, so that the page's current event is this one).
    let rep = replay(&scenario, &result).expect("replays");
    let round = |t: f64| format!("{t:.2}");
    let times: Vec<String> = result.decisions.iter().map(|d| round(d.time)).collect();
    let n = (0..result.decisions.len())
        .filter(|&n| times.get(n + 1).is_none_or(|next| *next != times[n]))
        .max_by_key(|&n| (rep.peers[n].len(), std::cmp::Reverse(n)))
        .expect("a decision");
    assert!(rep.peers[n].len() >= 2, "a decision with robots in range");
    let at = dom(&chrome, dir, &ep.page, &format!("t={}", times[n]));
    let names: Vec<String> = rep.peers[n].iter().map(u32::to_string).collect();
    let event = text_of(&at, "event");
    assert!(
        event.starts_with(&format!("decision {}/", n + 1))
            && event.ends_with(&format!("in range: {}", names.join(", "))),
        "{event} (the replay has {names:?} in range at decision {})",
        n + 1
    );

    // The screenshot at t = 0: not blank, the depot where the scenario puts it, every task open.
    let img = screenshot(&chrome, dir, &ep.page, "t=0", "start.png");
    assert_eq!((img.width, img.height), WINDOW);
    let (dx, dy) = map_pixel(&scenario, scenario.depot[0], scenario.depot[1]);
    for (ox, oy) in [
        (0.0, 0.0),
        (-4.0, -4.0),
        (4.0, 4.0),
        (-4.0, 4.0),
        (4.0, -4.0),
    ] {
        let c = img.at(dx + ox, dy + oy);
        assert!(near(c, DEPOT), "no depot at ({dx}+{ox}, {dy}+{oy}): {c:?}");
    }
    let depot_pixels = img.rgb.iter().filter(|&&c| near(c, DEPOT)).count();
    assert!(
        (150..=400).contains(&depot_pixels),
        "the depot is one 14 px square, not {depot_pixels} pixels"
    );
    let white = img.rgb.iter().filter(|&&c| c == [255, 255, 255]).count();
    assert!(
        white < img.rgb.len() * 97 / 100,
        "the page is blank: {white} of {} pixels white",
        img.rgb.len()
    );
    let open = tasks_coloured(&img, &scenario, |_| OPEN);
    assert!(
        open >= 0.8,
        "only {open:.2} of the tasks drawn open at t = 0"
    );

    // At the end: done tasks green, the others red.
    let img = screenshot(&chrome, dir, &ep.page, "t=end", "end.png");
    let right = tasks_coloured(&img, &scenario, |j| {
        if result.tasks[j].done {
            DONE
        } else {
            MISSED
        }
    });
    assert!(
        right >= 0.8,
        "only {right:.2} of the tasks drawn in their end state"
    );
    // A failed robot (SPEC 7.3) is marked where it stopped: robot 0 failing just after its
    // first delivery (the replay's failure list set by hand, to place it exactly).
    let labels = Labels {
        scenario: "s.json".into(),
        result: "r.json".into(),
    };
    let mut rep = rep;
    let first = rep
        .legs
        .iter()
        .find(|l| l.robot == 0 && matches!(l.target, Target::Task(_)) && l.delivered.is_some())
        .expect("robot 0 reaches a task")
        .clone();
    let Target::Task(task) = first.target else {
        unreachable!("a task leg")
    };
    rep.failures.push((0, first.arrival + 0.001));
    let failed_page = dir.join("failed.html");
    std::fs::write(&failed_page, page_of(&scenario, &result, &rep, &labels)).expect("page");
    let after = dom(&chrome, dir, &failed_page, "t=end");
    assert!(text_of(&after, "status").ends_with("failed 1"), "{after}");
    let img = screenshot(&chrome, dir, &failed_page, "t=end", "failed.png");
    let t = &scenario.tasks[task as usize - 1];
    let (fx, fy) = map_pixel(&scenario, t.x, t.y);
    let c = img.at(fx, fy);
    assert!(
        near(c, FAILED),
        "no failure mark at task {task} ({fx}, {fy}): {c:?}"
    );

    // A mixed fleet with half the tasks released online (SPEC 7.1, 7.2): at t = 0 the page
    // counts the tasks not released yet, and draws them as rings, not discs.
    let var = episode(
        "40",
        "6",
        &["--online", "0.5", "--fleet", "3:speed=0.02,capacity=3;3"],
    );
    let vs = Scenario::from_json(&std::fs::read_to_string(&var.scenario).expect("scenario"))
        .expect("valid scenario");
    let later = vs.tasks.iter().filter(|t| t.release > 0.0).count();
    assert_eq!(later, 20);
    let start = dom(&chrome, dir, &var.page, "t=0");
    let status = text_of(&start, "status");
    assert!(
        status.contains(&format!("open {} ", 40 - later))
            && status.contains(&format!("not released yet {later} ")),
        "{status}"
    );
    assert!(text_of(&start, "meta").contains("a mixed fleet"));
    let img = screenshot(&chrome, dir, &var.page, "t=0", "variant.png");
    let released = tasks_coloured(&img, &vs, |_| OPEN);
    assert!(
        (0.8 * 0.5..=0.5).contains(&released),
        "{released:.2} of the tasks drawn open at t = 0, half of them are released then"
    );

    say(&format!(
        "the episode viewer in headless Chromium: checked in {:.1} s (9 page loads)",
        started.elapsed().as_secs_f64()
    ));
}
