//! The scenario of SPEC section 1, its JSON form, and its validation.

use serde::{Deserialize, Serialize};

use crate::geom::Point;

/// The format tag of a scenario file.
pub const SCENARIO_FORMAT: &str = "mrta-ct/1";

// The bounds of a valid scenario (docs/spec-notes.md, "Input bounds"): far beyond any real
// collective-transport team, near enough that an absurd file is refused before anything is
// allocated for it, and small enough that every sum and product the engines compute stays
// finite and exact where it must be.

/// Most robots in a scenario (`robots.count`, and `--robots`).
pub const MAX_ROBOTS: u32 = 10_000;
/// Most tasks in a scenario (the length of `tasks`, and `--tasks`).
pub const MAX_TASKS: usize = 100_000;
/// Largest |coordinate| of the depot and of a task, km.
pub const MAX_COORD: f64 = 1e6;
/// Largest `robots.max_range` and `comm_range`, km.
pub const MAX_RANGE: f64 = 1e6;
/// Largest `robots.speed`, km/s.
pub const MAX_SPEED: f64 = 1e3;
/// Latest deadline, s.
pub const MAX_DEADLINE: f64 = 1e9;

/// One task as written in a scenario file: `tasks[j]` is task j + 1.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskSpec {
    pub x: f64,
    pub y: f64,
    /// Payload units to deliver, >= 1.
    pub demand: u32,
    /// Hard deadline, seconds from the start.
    pub deadline: f64,
    /// When the task is released (SPEC 7.2), seconds; 0 (the default, not written) means it
    /// exists from the start.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub release: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl TaskSpec {
    pub fn pos(&self) -> Point {
        Point::new(self.x, self.y)
    }
}

/// The robot team: all start at the depot, full, at t = 0. The three values are every robot's
/// unless `overrides` (SPEC 7.1) gives a robot its own.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotsSpec {
    pub count: u32,
    /// km/s.
    pub speed: f64,
    /// km of travel between two depot visits.
    pub max_range: f64,
    /// Payload units carried when full.
    pub capacity: u32,
    /// Per-robot values (SPEC 7.1), each robot at most once; empty (the default, not written)
    /// is a homogeneous team.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub overrides: Vec<RobotOverride>,
}

/// One robot's own values (SPEC 7.1); a value left out is the `robots` default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotOverride {
    pub robot: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_range: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capacity: Option<u32>,
}

/// Robot k's speed, max range and capacity: its override, else the defaults (SPEC 7.1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotValues {
    /// km/s.
    pub speed: f64,
    /// km.
    pub max_range: f64,
    pub capacity: u32,
}

impl RobotsSpec {
    /// Every robot's values, `[k]` for robot k (the spec must be valid).
    pub fn values(&self) -> Vec<RobotValues> {
        let default = RobotValues {
            speed: self.speed,
            max_range: self.max_range,
            capacity: self.capacity,
        };
        let mut all = vec![default; self.count as usize];
        for o in &self.overrides {
            if let Some(v) = all.get_mut(o.robot as usize) {
                *v = RobotValues {
                    speed: o.speed.unwrap_or(default.speed),
                    max_range: o.max_range.unwrap_or(default.max_range),
                    capacity: o.capacity.unwrap_or(default.capacity),
                };
            }
        }
        all
    }
}

/// A scenario (SPEC 1). Unknown fields are accepted and ignored: SPEC 1 lets files add fields.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    pub format: String,
    pub depot: [f64; 2],
    pub tasks: Vec<TaskSpec>,
    pub robots: RobotsSpec,
    /// km; `None` is unlimited.
    pub comm_range: Option<f64>,
    /// Robot failures (SPEC 7.3), at most one per robot; empty (the default, not written): none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub failures: Vec<FailureSpec>,
    /// Present only in the robots' copy of a scenario with online tasks ([`Scenario::robots_copy`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub withheld: Option<Withheld>,
}

/// A robot failure (SPEC 7.3): robot `robot` fails at `time`, or just before the decision with
/// index `event` (after `event` decisions are logged); exactly one of the two is given.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FailureSpec {
    pub robot: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub event: Option<u64>,
}

/// When a failure happens (a valid [`FailureSpec`]'s one field).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FailAt {
    /// Just before the first event whose time is >= this.
    Time(f64),
    /// Just before the decision with this index.
    Event(u64),
}

impl FailureSpec {
    /// When it happens (`time` if given, else `event`; a valid spec has exactly one).
    pub fn at(&self) -> FailAt {
        match (self.time, self.event) {
            (Some(t), _) => FailAt::Time(t),
            (None, e) => FailAt::Event(e.unwrap_or(0)),
        }
    }
}

/// What the robots' copy of a scenario leaves out (SPEC 7.2 in the swarm): every task released
/// after t = 0. A robot learns such a task only from the world's announcement at its release;
/// the copy says only which ids are announced later and the alpha of the whole file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Withheld {
    /// The withheld tasks' ids (>= 1, ascending); `tasks` lists the other tasks in id order.
    pub ids: Vec<u32>,
    /// alpha of SPEC 4.1 over every task of the full scenario (SPEC 7.2: the latest deadline
    /// of all tasks, released or not).
    pub alpha: f64,
}

/// Why a scenario was refused. The message always names the field.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ScenarioError {
    #[error("{field}: {problem}")]
    Invalid { field: String, problem: String },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
}

fn invalid(field: impl Into<String>, problem: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        field: field.into(),
        problem: problem.into(),
    }
}

/// A number as a message shows it: plain, or in exponent form when plain would be long
/// (`1e300`, not 301 digits).
fn shown(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 || (1e-4..1e16).contains(&a) {
        v.to_string()
    } else {
        format!("{v:e}")
    }
}

/// A depot or task coordinate within [-MAX_COORD, MAX_COORD] (already known to be finite).
fn within_coord(field: String, v: f64) -> Result<(), ScenarioError> {
    if v.abs() > MAX_COORD {
        return Err(invalid(
            field,
            format!(
                "must be within [-{MAX_COORD:e}, {MAX_COORD:e}] km, got {}",
                shown(v)
            ),
        ));
    }
    Ok(())
}

/// A robot value as `robots` and its overrides require; the error names `field`.
pub fn check_speed(field: &str, v: f64) -> Result<(), ScenarioError> {
    if !v.is_finite() || v <= 0.0 {
        return Err(invalid(field, format!("must be finite and > 0, got {v}")));
    }
    if v > MAX_SPEED {
        return Err(invalid(
            field,
            format!("must be <= {MAX_SPEED} km/s, got {}", shown(v)),
        ));
    }
    Ok(())
}

/// A robot value as `robots` and its overrides require; the error names `field`.
pub fn check_max_range(field: &str, v: f64) -> Result<(), ScenarioError> {
    if !v.is_finite() || v <= 0.0 {
        return Err(invalid(field, format!("must be finite and > 0, got {v}")));
    }
    if v > MAX_RANGE {
        return Err(invalid(
            field,
            format!("must be <= {MAX_RANGE:e} km, got {}", shown(v)),
        ));
    }
    Ok(())
}

/// A robot value as `robots` and its overrides require; the error names `field`.
pub fn check_capacity(field: &str, v: u32) -> Result<(), ScenarioError> {
    if v < 1 {
        return Err(invalid(field, format!("must be >= 1, got {v}")));
    }
    Ok(())
}

/// Each of `robots` (the `robot` fields of the list `list`) a robot index below `count`, and
/// none twice; the error names the entry and, for a repeat, the first one.
fn once_each(
    robots: impl Iterator<Item = u32>,
    count: u32,
    list: &str,
    twice: &str,
) -> Result<(), ScenarioError> {
    let mut first_at: Vec<Option<usize>> = Vec::new();
    for (j, k) in robots.enumerate() {
        let field = format!("{list}[{j}].robot");
        if k >= count {
            return Err(invalid(
                field,
                format!("must be a robot index below robots.count ({count}), got {k}"),
            ));
        }
        if first_at.is_empty() {
            first_at.resize(count as usize, None);
        }
        if let Some(first) = first_at[k as usize].replace(j) {
            return Err(invalid(
                field,
                format!("robot {k} {twice} (first at {list}[{first}])"),
            ));
        }
    }
    Ok(())
}

/// Checks one task as SPEC 1 and 7.2 require; `field(name)` names the bad field.
pub fn check_task(field: impl Fn(&str) -> String, t: &TaskSpec) -> Result<(), ScenarioError> {
    let f = field;
    if !t.x.is_finite() {
        return Err(invalid(f("x"), format!("must be finite, got {}", t.x)));
    }
    if !t.y.is_finite() {
        return Err(invalid(f("y"), format!("must be finite, got {}", t.y)));
    }
    within_coord(f("x"), t.x)?;
    within_coord(f("y"), t.y)?;
    if t.demand < 1 {
        return Err(invalid(
            f("demand"),
            format!("must be >= 1, got {}", t.demand),
        ));
    }
    if !t.deadline.is_finite() || t.deadline < 0.0 {
        return Err(invalid(
            f("deadline"),
            format!("must be finite and >= 0, got {}", t.deadline),
        ));
    }
    if t.deadline > MAX_DEADLINE {
        return Err(invalid(
            f("deadline"),
            format!("must be <= {MAX_DEADLINE:e} s, got {}", shown(t.deadline)),
        ));
    }
    if !t.release.is_finite() || t.release < 0.0 {
        return Err(invalid(
            f("release"),
            format!("must be finite and >= 0, got {}", t.release),
        ));
    }
    if t.release > t.deadline {
        return Err(invalid(
            f("release"),
            format!(
                "must not be after the task's deadline ({}), got {}",
                shown(t.deadline),
                shown(t.release)
            ),
        ));
    }
    Ok(())
}

impl Scenario {
    /// Whether the file uses SPEC 7.2 (some task released after t = 0).
    pub fn has_releases(&self) -> bool {
        self.tasks.iter().any(|t| t.release > 0.0)
            || self.withheld.as_ref().is_some_and(|w| !w.ids.is_empty())
    }

    pub fn depot(&self) -> Point {
        Point::new(self.depot[0], self.depot[1])
    }

    /// Every task of the scenario, withheld ones included.
    pub fn num_tasks(&self) -> usize {
        self.tasks.len() + self.withheld.as_ref().map_or(0, |w| w.ids.len())
    }

    /// The robots' copy: the same scenario without the tasks released after t = 0, which the
    /// world announces at their release (a scenario without online tasks is its own copy).
    pub fn robots_copy(&self) -> Scenario {
        if !self.has_releases() || self.withheld.is_some() {
            return self.clone();
        }
        let ids = (1..)
            .zip(&self.tasks)
            .filter(|(_, t)| t.release > 0.0)
            .map(|(id, _)| id)
            .collect();
        Scenario {
            tasks: self
                .tasks
                .iter()
                .filter(|t| t.release == 0.0)
                .cloned()
                .collect(),
            withheld: Some(Withheld {
                ids,
                alpha: self.alpha(),
            }),
            ..self.clone()
        }
    }

    pub fn num_robots(&self) -> usize {
        self.robots.count as usize
    }

    /// alpha of SPEC 4.1: the latest deadline in the scenario (1.0 for a scenario without tasks).
    pub fn alpha(&self) -> f64 {
        if let Some(w) = &self.withheld {
            return w.alpha;
        }
        self.tasks
            .iter()
            .map(|t| t.deadline)
            .fold(None, |m: Option<f64>, d| Some(m.map_or(d, |m| m.max(d))))
            .unwrap_or(1.0)
    }

    /// Parses and validates a scenario from JSON text.
    pub fn from_json(text: &str) -> Result<Self, ScenarioError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let scenario: Scenario =
            serde_path_to_error::deserialize(de).map_err(|e| ScenarioError::Parse {
                path: match e.path().to_string() {
                    p if p == "." => "scenario".to_string(),
                    p => p,
                },
                message: e.inner().to_string(),
            })?;
        scenario.validate()?;
        Ok(scenario)
    }

    /// The canonical JSON form: pretty-printed, fields in a fixed order, floats round-trip exactly.
    pub fn to_json(&self) -> String {
        // Serializing plain data with derived impls cannot fail.
        let mut s = serde_json::to_string_pretty(self).unwrap_or_default();
        s.push('\n');
        s
    }

    /// Checks every rule of SPEC 1; the error names the first bad field.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.format != SCENARIO_FORMAT {
            return Err(invalid(
                "format",
                format!("expected \"{SCENARIO_FORMAT}\", got \"{}\"", self.format),
            ));
        }
        for (i, v) in self.depot.iter().enumerate() {
            if !v.is_finite() {
                return Err(invalid(
                    format!("depot[{i}]"),
                    format!("must be finite, got {v}"),
                ));
            }
            within_coord(format!("depot[{i}]"), *v)?;
        }
        if self.num_tasks() > MAX_TASKS {
            return Err(invalid(
                "tasks",
                format!(
                    "must hold at most {MAX_TASKS} tasks, got {}",
                    self.num_tasks()
                ),
            ));
        }
        for (j, t) in self.tasks.iter().enumerate() {
            check_task(|name| format!("tasks[{j}].{name}"), t)?;
        }
        if let Some(w) = &self.withheld {
            let total = self.num_tasks();
            for (j, pair) in w.ids.windows(2).enumerate() {
                if pair[1] <= pair[0] {
                    return Err(invalid(
                        format!("withheld.ids[{}]", j + 1),
                        format!("must be ascending, got {} after {}", pair[1], pair[0]),
                    ));
                }
            }
            if let Some((j, id)) = w
                .ids
                .iter()
                .enumerate()
                .find(|(_, &id)| id < 1 || id as usize > total)
            {
                return Err(invalid(
                    format!("withheld.ids[{j}]"),
                    format!("must be a task id in 1..={total}, got {id}"),
                ));
            }
            let latest = self.tasks.iter().map(|t| t.deadline).fold(0.0, f64::max);
            if !w.alpha.is_finite() || w.alpha < latest || w.alpha > MAX_DEADLINE {
                return Err(invalid(
                    "withheld.alpha",
                    format!(
                        "must be finite, <= {MAX_DEADLINE:e} s and no earlier than every listed \
                         deadline ({}), got {}",
                        shown(latest),
                        shown(w.alpha)
                    ),
                ));
            }
        }
        let r = &self.robots;
        if r.count < 1 {
            return Err(invalid(
                "robots.count",
                format!("must be >= 1, got {}", r.count),
            ));
        }
        if r.count > MAX_ROBOTS {
            return Err(invalid(
                "robots.count",
                format!("must be <= {MAX_ROBOTS}, got {}", r.count),
            ));
        }
        check_speed("robots.speed", r.speed)?;
        check_max_range("robots.max_range", r.max_range)?;
        check_capacity("robots.capacity", r.capacity)?;
        let robots = r.overrides.iter().map(|o| o.robot);
        once_each(robots, r.count, "robots.overrides", "is listed twice")?;
        for (j, o) in r.overrides.iter().enumerate() {
            let f = |name: &str| format!("robots.overrides[{j}].{name}");
            if let Some(v) = o.speed {
                check_speed(&f("speed"), v)?;
            }
            if let Some(v) = o.max_range {
                check_max_range(&f("max_range"), v)?;
            }
            if let Some(v) = o.capacity {
                check_capacity(&f("capacity"), v)?;
            }
        }
        once_each(
            self.failures.iter().map(|f| f.robot),
            r.count,
            "failures",
            "fails twice",
        )?;
        for (j, fl) in self.failures.iter().enumerate() {
            let f = |name: &str| format!("failures[{j}].{name}");
            match (fl.time, fl.event) {
                (Some(_), Some(_)) | (None, None) => {
                    return Err(invalid(
                        format!("failures[{j}]"),
                        "must give exactly one of time and event",
                    ));
                }
                (Some(t), None) if !t.is_finite() || t <= 0.0 => {
                    return Err(invalid(
                        f("time"),
                        format!("must be finite and > 0, got {t}"),
                    ));
                }
                _ => {}
            }
        }
        if let Some(c) = self.comm_range {
            if !c.is_finite() || c < 0.0 {
                return Err(invalid(
                    "comm_range",
                    format!("must be finite and >= 0, or null for unlimited, got {c}"),
                ));
            }
            if c > MAX_RANGE {
                return Err(invalid(
                    "comm_range",
                    format!(
                        "must be <= {MAX_RANGE:e} km, or null for unlimited, got {}",
                        shown(c)
                    ),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good() -> String {
        r#"{
          "format": "mrta-ct/1",
          "depot": [0.42, 0.17],
          "tasks": [ { "x": 0.9, "y": 0.3, "demand": 4, "deadline": 312.5 } ],
          "robots": { "count": 6, "speed": 0.01, "max_range": 4.0, "capacity": 6 },
          "comm_range": null
        }"#
        .to_string()
    }

    fn refused(text: &str) -> String {
        Scenario::from_json(text)
            .expect_err("must be refused")
            .to_string()
    }

    #[test]
    fn spec_example_loads_and_round_trips() {
        let s = Scenario::from_json(&good()).expect("valid");
        assert_eq!(s.tasks.len(), 1);
        assert_eq!(s.comm_range, None);
        let again = Scenario::from_json(&s.to_json()).expect("round trip");
        assert_eq!(s, again);
        assert_eq!(s.to_json(), again.to_json());
    }

    #[test]
    fn refusals_name_the_field() {
        let g = good();
        let m = refused(&g.replace("\"demand\": 4", "\"demand\": 0"));
        assert!(m.starts_with("tasks[0].demand"), "{m}");
        let m = refused(&g.replace("\"x\": 0.9", "\"x\": 1e999"));
        assert!(m.starts_with("tasks[0].x"), "{m}");
        let m = refused(&g.replace("\"x\": 0.9", "\"x\": NaN"));
        assert!(m.starts_with("tasks[0].x"), "{m}");
        let m = refused(&g.replace("\"count\": 6", "\"count\": 0"));
        assert!(m.starts_with("robots.count"), "{m}");
        let m = refused(&g.replace("mrta-ct/1", "mrta-ct/9"));
        assert!(m.starts_with("format"), "{m}");
        let m = refused(&g.replace("\"deadline\": 312.5", "\"oops\": 1"));
        assert!(m.contains("oops") || m.contains("deadline"), "{m}");
        let m = refused(&g.replace(", \"deadline\": 312.5", ""));
        assert!(m.starts_with("tasks[0]") && m.contains("deadline"), "{m}");
        let m = refused(&g.replace("\"speed\": 0.01", "\"speed\": -1"));
        assert!(m.starts_with("robots.speed"), "{m}");
        let m = refused(&g.replace("\"comm_range\": null", "\"comm_range\": -0.5"));
        assert!(m.starts_with("comm_range"), "{m}");
        let m = refused(&g.replace("\"depot\": [0.42, 0.17],", ""));
        assert!(m.contains("depot"), "{m}");
    }

    #[test]
    fn bounds_are_refused_naming_the_field() {
        let g = good();
        let cases = [
            (
                "\"count\": 6",
                "\"count\": 10001",
                "robots.count: must be <= 10000, got 10001",
            ),
            (
                "\"x\": 0.9",
                "\"x\": 1000000.5",
                "tasks[0].x: must be within [-1e6, 1e6] km",
            ),
            (
                "\"y\": 0.3",
                "\"y\": -2e6",
                "tasks[0].y: must be within [-1e6, 1e6] km, got -2000000",
            ),
            (
                "[0.42, 0.17]",
                "[0.42, 1e300]",
                "depot[1]: must be within [-1e6, 1e6] km, got 1e300",
            ),
            (
                "\"speed\": 0.01",
                "\"speed\": 1000.5",
                "robots.speed: must be <= 1000 km/s, got 1000.5",
            ),
            (
                "\"speed\": 0.01",
                "\"speed\": 1e300",
                "robots.speed: must be <= 1000 km/s, got 1e300",
            ),
            (
                "\"max_range\": 4.0",
                "\"max_range\": 2e6",
                "robots.max_range: must be <= 1e6 km",
            ),
            (
                "\"comm_range\": null",
                "\"comm_range\": 1e7",
                "comm_range: must be <= 1e6 km",
            ),
            (
                "\"deadline\": 312.5",
                "\"deadline\": 1e10",
                "tasks[0].deadline: must be <= 1e9 s, got 10000000000",
            ),
        ];
        for (from, to, want) in cases {
            let text = g.replace(from, to);
            assert_ne!(text, g, "{to}");
            let m = refused(&text);
            assert!(m.starts_with(want), "{to}: {m}");
        }
        // Exactly at the bounds: valid.
        let at = g
            .replace("\"count\": 6", "\"count\": 10000")
            .replace("\"x\": 0.9", "\"x\": -1e6")
            .replace("\"y\": 0.3", "\"y\": 1e6")
            .replace("[0.42, 0.17]", "[1e6, -1e6]")
            .replace("\"speed\": 0.01", "\"speed\": 1000")
            .replace("\"max_range\": 4.0", "\"max_range\": 1e6")
            .replace("\"capacity\": 6", "\"capacity\": 4294967295")
            .replace("\"demand\": 4", "\"demand\": 4294967295")
            .replace("\"comm_range\": null", "\"comm_range\": 1e6")
            .replace("\"deadline\": 312.5", "\"deadline\": 1e9");
        let s = Scenario::from_json(&at).expect("at the bounds");
        assert_eq!(Scenario::from_json(&s.to_json()).expect("round trip"), s);
    }

    /// SPEC 7.1, 7.2: the extensions parse, round-trip, and are refused naming the field.
    #[test]
    fn extensions_parse_and_refusals_name_the_field() {
        let g = good();
        let over = |list: &str| {
            g.replace(
                "\"capacity\": 6 }",
                &format!("\"capacity\": 6, \"overrides\": [{list}] }}"),
            )
        };
        let s = Scenario::from_json(&over(
            r#"{ "robot": 5, "speed": 0.02 }, { "robot": 0, "capacity": 2, "max_range": 3 }"#,
        ))
        .expect("valid overrides");
        let v = s.robots.values();
        assert_eq!(
            (v[5].speed, v[5].max_range, v[5].capacity),
            (0.02, 4.0, 6),
            "what is not given is the default"
        );
        assert_eq!((v[0].speed, v[0].max_range, v[0].capacity), (0.01, 3.0, 2));
        assert_eq!(v[1], v[2]);
        assert_eq!(Scenario::from_json(&s.to_json()), Ok(s.clone()));
        assert!(s.to_json().contains("overrides"));
        let released = g.replace(
            "\"deadline\": 312.5",
            "\"deadline\": 312.5, \"release\": 312.5",
        );
        let r = Scenario::from_json(&released).expect("a release on the deadline is valid");
        assert!(r.has_releases());
        assert_eq!(r.tasks[0].release, 312.5);
        assert_eq!(Scenario::from_json(&r.to_json()), Ok(r));
        // Without the fields (or with their defaults) the canonical form is today's.
        let plain = Scenario::from_json(&g).expect("valid");
        assert!(!plain.has_releases());
        let zero = g.replace("\"deadline\": 312.5", "\"deadline\": 312.5, \"release\": 0");
        assert_eq!(
            Scenario::from_json(&zero).expect("valid").to_json(),
            plain.to_json()
        );
        assert_eq!(
            Scenario::from_json(&over("")).expect("valid").to_json(),
            plain.to_json()
        );
        assert!(!plain.to_json().contains("release") && !plain.to_json().contains("overrides"));

        let cases = [
            (
                over(r#"{ "robot": 6 }"#),
                "robots.overrides[0].robot: must be a robot index below robots.count (6), got 6",
            ),
            (
                over(r#"{ "robot": 2 }, { "robot": 4 }, { "robot": 2, "speed": 1 }"#),
                "robots.overrides[2].robot: robot 2 is listed twice (first at robots.overrides[0])",
            ),
            (
                over(r#"{ "robot": 1, "speed": 0 }"#),
                "robots.overrides[0].speed: must be finite and > 0, got 0",
            ),
            (
                over(r#"{ "robot": 1, "speed": 1001 }"#),
                "robots.overrides[0].speed: must be <= 1000 km/s",
            ),
            (
                over(r#"{ "robot": 1 }, { "robot": 3, "max_range": -1 }"#),
                "robots.overrides[1].max_range: must be finite and > 0, got -1",
            ),
            (
                over(r#"{ "robot": 1, "max_range": 2e6 }"#),
                "robots.overrides[0].max_range: must be <= 1e6 km",
            ),
            (
                over(r#"{ "robot": 1, "capacity": 0 }"#),
                "robots.overrides[0].capacity: must be >= 1, got 0",
            ),
            (over(r#"{ "speed": 1 }"#), "robots.overrides[0]"),
            (over(r#"{ "robot": -1 }"#), "robots.overrides[0].robot"),
            (
                g.replace(
                    "\"deadline\": 312.5",
                    "\"deadline\": 312.5, \"release\": 312.6",
                ),
                "tasks[0].release: must not be after the task's deadline (312.5), got 312.6",
            ),
            (
                g.replace(
                    "\"deadline\": 312.5",
                    "\"deadline\": 312.5, \"release\": -1",
                ),
                "tasks[0].release: must be finite and >= 0, got -1",
            ),
            (
                g.replace(
                    "\"deadline\": 312.5",
                    "\"deadline\": 312.5, \"release\": 1e999",
                ),
                "tasks[0].release",
            ),
            (
                g.replace(
                    "\"deadline\": 312.5",
                    "\"deadline\": 312.5, \"release\": null",
                ),
                "tasks[0].release",
            ),
        ];
        for (text, want) in cases {
            assert_ne!(text, g);
            let m = refused(&text);
            assert!(m.starts_with(want), "{want}: {m}");
        }
        // Non-finite values that JSON cannot carry, through the struct.
        let mut s = Scenario::from_json(&g).expect("valid");
        s.tasks[0].release = f64::NAN;
        let m = s.validate().expect_err("NaN").to_string();
        assert!(m.starts_with("tasks[0].release: must be finite"), "{m}");
        s.tasks[0].release = f64::INFINITY;
        let m = s.validate().expect_err("inf").to_string();
        assert!(m.starts_with("tasks[0].release: must be finite"), "{m}");
    }

    #[test]
    fn too_many_tasks_are_refused() {
        let mut s = Scenario::from_json(&good()).expect("valid");
        s.tasks = vec![s.tasks[0].clone(); MAX_TASKS];
        s.validate().expect("at the bound");
        s.tasks.push(s.tasks[0].clone());
        let m = s.validate().expect_err("over").to_string();
        assert_eq!(m, "tasks: must hold at most 100000 tasks, got 100001");
    }

    /// The robots' copy (SPEC 7.2 in the swarm): online tasks left out, their ids and the
    /// whole file's alpha kept; it round-trips and its own fields are validated.
    #[test]
    fn the_robots_copy_withholds_online_tasks() {
        let mut s = Scenario::from_json(&good()).expect("valid");
        let first = s.tasks[0].clone();
        let late = |release, deadline| TaskSpec {
            release,
            deadline,
            ..first.clone()
        };
        s.tasks = vec![
            first.clone(),
            late(10.0, 900.0),
            first.clone(),
            late(5.0, 40.0),
        ];
        s.validate().expect("valid");
        assert_eq!(s.robots_copy().robots_copy(), s.robots_copy(), "idempotent");
        let c = s.robots_copy();
        assert_eq!(c.tasks, vec![first.clone(), first.clone()]);
        assert_eq!(
            c.withheld,
            Some(Withheld {
                ids: vec![2, 4],
                alpha: 900.0
            })
        );
        assert_eq!((c.num_tasks(), c.alpha()), (4, 900.0));
        assert!(c.has_releases());
        assert_eq!(Scenario::from_json(&c.to_json()).expect("round trip"), c);
        let without = Scenario::from_json(&good()).expect("valid");
        assert_eq!(without.robots_copy(), without, "nothing to withhold");
        assert!(!without.to_json().contains("withheld"));

        let bad = |ids: Vec<u32>, alpha: f64| {
            let mut b = c.clone();
            b.withheld = Some(Withheld { ids, alpha });
            b.validate().expect_err("refused").to_string()
        };
        let m = bad(vec![4, 2], 900.0);
        assert_eq!(m, "withheld.ids[1]: must be ascending, got 2 after 4");
        let m = bad(vec![2, 2], 900.0);
        assert!(m.starts_with("withheld.ids[1]: must be ascending"), "{m}");
        let m = bad(vec![0, 2], 900.0);
        assert_eq!(m, "withheld.ids[0]: must be a task id in 1..=4, got 0");
        let m = bad(vec![2, 5], 900.0);
        assert_eq!(m, "withheld.ids[1]: must be a task id in 1..=4, got 5");
        let m = bad(vec![2, 4], 100.0);
        assert!(m.starts_with("withheld.alpha: must be finite"), "{m}");
        assert!(m.contains("(312.5), got 100"), "{m}");
        let m = bad(vec![2, 4], f64::NAN);
        assert!(m.starts_with("withheld.alpha"), "{m}");
    }

    /// Property tests (proptest, 256 cases each): no text makes the parser panic, and what it
    /// accepts is valid and round-trips.
    mod props {
        use super::*;
        use proptest::prelude::*;
        use serde_json::{json, Value};

        /// Numbers around every bound, and any others.
        fn number() -> impl Strategy<Value = Value> {
            prop_oneof![
                prop::sample::select(vec![
                    json!(0),
                    json!(-0.0),
                    json!(1),
                    json!(-1),
                    json!(0.5),
                    json!(1e6),
                    json!(1_000_000.000_001),
                    json!(-1e6),
                    json!(1e9),
                    json!(1e9 + 1.0),
                    json!(1000),
                    json!(1000.0001),
                    json!(10_000),
                    json!(10_001),
                    json!(100_000),
                    json!(u32::MAX),
                    json!(u64::from(u32::MAX) + 1),
                    json!(u64::MAX),
                    json!(i64::MIN),
                    json!(1e300),
                    json!(-1e300),
                    json!(5e-324),
                    json!(f64::MAX),
                ]),
                any::<f64>().prop_filter_map("finite", |v| serde_json::Number::from_f64(v)
                    .map(Value::Number)),
                any::<i64>().prop_map(Value::from),
                any::<u32>().prop_map(Value::from),
            ]
        }

        fn value() -> impl Strategy<Value = Value> {
            let leaf = prop_oneof![
                number(),
                Just(Value::Null),
                any::<bool>().prop_map(Value::Bool),
                prop_oneof![Just("mrta-ct/1".to_string()), "\\PC{0,8}"].prop_map(Value::String),
            ];
            leaf.prop_recursive(3, 24, 4, |inner| {
                prop_oneof![
                    prop::collection::vec(inner.clone(), 0..4).prop_map(Value::Array),
                    prop::collection::btree_map("[a-z_]{1,9}", inner, 0..4)
                        .prop_map(|m| Value::Object(m.into_iter().collect())),
                ]
            })
        }

        /// Every place a mutation may hit, as a JSON pointer.
        const PLACES: &[&str] = &[
            "",
            "/format",
            "/depot",
            "/depot/0",
            "/depot/1",
            "/tasks",
            "/tasks/0",
            "/tasks/0/x",
            "/tasks/0/y",
            "/tasks/0/demand",
            "/tasks/0/deadline",
            "/robots",
            "/robots/count",
            "/robots/speed",
            "/robots/max_range",
            "/robots/capacity",
            "/comm_range",
        ];

        /// Replaces (or, with `None`, removes) the value at `place`; `extra` adds a field.
        fn mutate(place: &str, with: Option<Value>, extra: Option<(String, Value)>) -> String {
            let mut v: Value = serde_json::from_str(&good()).expect("good JSON");
            match (v.pointer_mut(place), with) {
                (Some(slot), Some(w)) => *slot = w,
                (Some(_), None) => {
                    let (parent, key) = place.rsplit_once('/').unwrap_or(("", place));
                    match v.pointer_mut(parent) {
                        Some(Value::Object(m)) => {
                            m.remove(key);
                        }
                        Some(Value::Array(a)) => {
                            a.clear();
                        }
                        _ => {}
                    }
                }
                (None, _) => {}
            }
            if let (Some((k, x)), Value::Object(m)) = (extra, &mut v) {
                m.insert(k, x);
            }
            v.to_string()
        }

        fn accepted_is_valid_and_round_trips(text: &str) {
            if let Ok(s) = Scenario::from_json(text) {
                assert_eq!(s.validate(), Ok(()));
                let json = s.to_json();
                let again = Scenario::from_json(&json).expect("its own JSON is valid");
                assert_eq!(again, s);
                assert_eq!(again.to_json(), json);
            }
        }

        fn coord() -> impl Strategy<Value = f64> {
            prop_oneof![
                Just(MAX_COORD),
                Just(-MAX_COORD),
                Just(0.0),
                Just(-0.0),
                Just(5e-324),
                -MAX_COORD..=MAX_COORD,
            ]
        }

        /// (0, hi]: the bound, the smallest numbers, and any between.
        fn positive(hi: f64) -> impl Strategy<Value = f64> {
            prop_oneof![Just(hi), Just(5e-324), Just(f64::MIN_POSITIVE), 1e-300..=hi]
        }

        fn count(hi: u32) -> impl Strategy<Value = u32> {
            prop_oneof![Just(1), Just(hi), 1..=hi]
        }

        pub(crate) fn valid_scenario(tasks: usize, robots: u32) -> impl Strategy<Value = Scenario> {
            let task = (
                coord(),
                coord(),
                count(u32::MAX),
                prop_oneof![Just(0.0), Just(MAX_DEADLINE), 0.0..=MAX_DEADLINE],
                // The release as a share of the deadline: none, the deadline itself, between.
                prop_oneof![Just(0.0), Just(0.0), Just(1.0), 0.0..=1.0f64],
            )
                .prop_map(|(x, y, demand, deadline, share)| TaskSpec {
                    x,
                    y,
                    demand,
                    deadline,
                    release: deadline * share,
                });
            // Overrides (SPEC 7.1) for some robots below 4, each value at its extremes or not
            // given; those beyond the count are dropped below.
            let value = (
                prop::option::of(positive(MAX_SPEED)),
                prop::option::of(positive(MAX_RANGE)),
                prop::option::of(count(u32::MAX)),
            );
            let overrides = prop::collection::btree_map(0..4u32, value, 0..=3);
            (
                coord(),
                coord(),
                prop::collection::vec(task, 0..=tasks),
                count(robots),
                positive(MAX_SPEED),
                positive(MAX_RANGE),
                count(u32::MAX),
                prop::option::of(prop_oneof![Just(0.0), positive(MAX_RANGE)]),
                overrides,
            )
                .prop_map(
                    |(dx, dy, tasks, count, speed, max_range, capacity, comm_range, overrides)| {
                        Scenario {
                            format: SCENARIO_FORMAT.to_string(),
                            depot: [dx, dy],
                            tasks,
                            robots: RobotsSpec {
                                count,
                                speed,
                                max_range,
                                capacity,
                                overrides: overrides
                                    .into_iter()
                                    .filter(|(k, _)| *k < count)
                                    .map(|(robot, (speed, max_range, capacity))| RobotOverride {
                                        robot,
                                        speed,
                                        max_range,
                                        capacity,
                                    })
                                    .collect(),
                            },
                            comm_range,
                            failures: Vec::new(),
                            withheld: None,
                        }
                    },
                )
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(256))]

            #[test]
            fn any_text_never_panics(text in "\\PC{0,200}") {
                accepted_is_valid_and_round_trips(&text);
            }

            #[test]
            fn json_ish_text_never_panics(tokens in prop::collection::vec(prop::sample::select(vec![
                "{", "}", "[", "]", ",", ":", "\"format\"", "\"mrta-ct/1\"", "\"depot\"",
                "\"tasks\"", "\"robots\"", "\"count\"", "\"x\"", "\"demand\"", "null", "1e999",
                "-1", "4294967296", "0.5", "\"", "\\u00", "true", " ",
            ]), 0..80)) {
                accepted_is_valid_and_round_trips(&tokens.concat());
            }

            #[test]
            fn mutated_scenarios_never_panic(
                place in prop::sample::select(PLACES),
                with in prop::option::weighted(0.9, value()),
                extra in prop::option::of(("[a-z_]{1,9}", value())),
            ) {
                accepted_is_valid_and_round_trips(&mutate(place, with, extra));
            }

            /// Small valid scenarios with values anywhere within the bounds (extremes
            /// included) run without a panic or an overflow (debug builds check), for up to 400
            /// events (a demand of u32::MAX served one unit at a time would take billions).
            #[test]
            fn valid_scenarios_run_without_panic(
                s in valid_scenario(5, 4),
                feas_rnd in any::<bool>(),
                seed in any::<u64>(),
            ) {
                use crate::decision::BuiltinPolicy;
                let env = crate::env::Env::new(&s);
                let policy = if feas_rnd { BuiltinPolicy::FeasRnd } else { BuiltinPolicy::Expert };
                let brains = (0..env.robots)
                    .map(|k| crate::robot::RobotBrain::new(&env, k, policy.instantiate(seed, k)))
                    .collect();
                let mut engine = crate::local::LocalEngine::new(&env, brains);
                let mut steps = 0;
                while steps < 400 && engine.step(&mut crate::local::Quiet) {
                    steps += 1;
                }
                for (w, t) in engine.world.remaining.iter().zip(&s.tasks) {
                    prop_assert!(*w <= t.demand);
                }
                let mut last = 0.0;
                for d in &engine.decisions {
                    prop_assert!(d.time.is_finite() && d.time >= last, "{:?}", d);
                    last = d.time;
                }
            }

            #[test]
            fn valid_scenarios_round_trip(s in valid_scenario(6, MAX_ROBOTS)) {
                prop_assert_eq!(s.validate(), Ok(()));
                let json = s.to_json();
                prop_assert_eq!(Scenario::from_json(&json), Ok(s));
            }
        }
    }
}
