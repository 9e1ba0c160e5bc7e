//! Variants of a preset draw: a mixed fleet (SPEC 7.1) and a share of tasks released online
//! (SPEC 7.2). `mrta generate`, `mrta run` and `mrta eval` take them as `--fleet` and
//! `--online`; each applies to a scenario after the preset's draw, so the depot and the tasks
//! are the same scenario's with or without them.

use std::fmt;
use std::str::FromStr;

use crate::rng::{StableRng, Stream};
use crate::scenario::{
    check_capacity, check_max_range, check_speed, RobotOverride, Scenario, MAX_ROBOTS,
};

/// One group of a fleet mix: `count` robots with these values (a value not given is the
/// `robots` default).
#[derive(Clone, Debug, PartialEq)]
pub struct FleetGroup {
    pub count: u32,
    pub speed: Option<f64>,
    pub max_range: Option<f64>,
    pub capacity: Option<u32>,
}

/// A fleet mix, `COUNT[:KEY=VALUE,...];...`, e.g. `4:speed=0.01,capacity=6;2:speed=0.02,capacity=3`:
/// groups in robot order (the first `COUNT` robots are group 1, and so on); keys `speed`
/// (km/s), `max_range` (km), `capacity` (units). A group without keys has the defaults.
#[derive(Clone, Debug, PartialEq)]
pub struct Fleet(pub Vec<FleetGroup>);

impl Fleet {
    /// The number of robots of the mix.
    pub fn robots(&self) -> u32 {
        self.0.iter().map(|g| g.count).sum()
    }

    /// Gives the scenario's robots the mix's values as `robots.overrides` (one entry per robot
    /// of a group with a key), replacing any it had. The scenario must have as many robots as
    /// the mix.
    pub fn apply(&self, s: &mut Scenario) -> Result<(), String> {
        if s.robots.count != self.robots() {
            return Err(format!(
                "--fleet \"{self}\" has {} robots, the scenario {}",
                self.robots(),
                s.robots.count
            ));
        }
        s.robots.overrides.clear();
        let mut robot = 0;
        for g in &self.0 {
            let plain = g.speed.is_none() && g.max_range.is_none() && g.capacity.is_none();
            for k in robot..robot + g.count {
                if !plain {
                    s.robots.overrides.push(RobotOverride {
                        robot: k,
                        speed: g.speed,
                        max_range: g.max_range,
                        capacity: g.capacity,
                    });
                }
            }
            robot += g.count;
        }
        Ok(())
    }
}

impl FromStr for Fleet {
    type Err = String;

    /// Parses and checks a mix; an error names the bad group and part.
    fn from_str(text: &str) -> Result<Self, String> {
        let mut groups = Vec::new();
        let mut total: u64 = 0;
        for (n, part) in text.split(';').enumerate() {
            let at = format!("group {} ({:?})", n + 1, part.trim());
            let part = part.trim();
            let (count, keys) = part.split_once(':').unwrap_or((part, ""));
            let count: u32 = count.trim().parse().map_err(|_| {
                format!("{at}: expected COUNT[:KEY=VALUE,...], the count {count:?} is not a number")
            })?;
            if count < 1 {
                return Err(format!("{at}: the count must be >= 1"));
            }
            total += u64::from(count);
            let mut g = FleetGroup {
                count,
                speed: None,
                max_range: None,
                capacity: None,
            };
            for kv in keys.split(',').map(str::trim).filter(|kv| !kv.is_empty()) {
                let Some((key, value)) = kv.split_once('=') else {
                    return Err(format!("{at}: expected KEY=VALUE, got {kv:?}"));
                };
                let (key, value) = (key.trim(), value.trim());
                let number = || {
                    value
                        .parse::<f64>()
                        .map_err(|_| format!("{at}: {key}: {value:?} is not a number"))
                };
                let repeated = || format!("{at}: {key} is given twice");
                let bad = |e: crate::scenario::ScenarioError| format!("{at}: {e}");
                match key {
                    "speed" => {
                        let v = number()?;
                        check_speed("speed", v).map_err(bad)?;
                        if g.speed.replace(v).is_some() {
                            return Err(repeated());
                        }
                    }
                    "max_range" => {
                        let v = number()?;
                        check_max_range("max_range", v).map_err(bad)?;
                        if g.max_range.replace(v).is_some() {
                            return Err(repeated());
                        }
                    }
                    "capacity" => {
                        let v: u32 = value.parse().map_err(|_| {
                            format!("{at}: capacity: {value:?} is not a whole number of units")
                        })?;
                        check_capacity("capacity", v).map_err(bad)?;
                        if g.capacity.replace(v).is_some() {
                            return Err(repeated());
                        }
                    }
                    _ => {
                        return Err(format!(
                            "{at}: unknown key {key:?}; known: speed, max_range, capacity"
                        ))
                    }
                }
            }
            groups.push(g);
        }
        if total > u64::from(MAX_ROBOTS) {
            return Err(format!(
                "the groups hold {total} robots, more than {MAX_ROBOTS}"
            ));
        }
        Ok(Fleet(groups))
    }
}

impl fmt::Display for Fleet {
    /// The canonical form, which parses back to the same mix.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (n, g) in self.0.iter().enumerate() {
            if n > 0 {
                f.write_str(";")?;
            }
            write!(f, "{}", g.count)?;
            let mut keys = Vec::new();
            if let Some(v) = g.speed {
                keys.push(format!("speed={v}"));
            }
            if let Some(v) = g.max_range {
                keys.push(format!("max_range={v}"));
            }
            if let Some(v) = g.capacity {
                keys.push(format!("capacity={v}"));
            }
            if !keys.is_empty() {
                write!(f, ":{}", keys.join(","))?;
            }
        }
        Ok(())
    }
}

/// A share, a number from 0 to 1 (`--online SHARE`, `mrta train --credit SHARE`).
pub fn parse_share(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("expected a share from 0 to 1, got {s:?}")),
    }
}

/// Releases `share` of the tasks online (SPEC 7.2) as the authors' environment draws start
/// times: round(share x N) tasks, chosen uniformly (a partial Fisher-Yates shuffle of the task
/// indices), each released at deadline x U[0, 0.5), in that order, from the `Online` stream of
/// `seed` (so the preset's draw is unchanged). Every other task gets release 0.
pub fn release_online(s: &mut Scenario, share: f64, seed: u64) {
    let n = s.tasks.len();
    let released = ((share * n as f64).round() as usize).min(n);
    let mut rng = StableRng::new(seed, Stream::Online);
    let mut order: Vec<usize> = (0..n).collect();
    for t in &mut s.tasks {
        t.release = 0.0;
    }
    for j in 0..released {
        let pick = j + rng.below((n - j) as u64) as usize;
        order.swap(j, pick);
        let task = &mut s.tasks[order[j]];
        task.release = task.deadline * rng.uniform(0.0, 0.5);
    }
}

/// The variant options of a preset draw, as `mrta generate`, `mrta run` and `mrta eval` take
/// them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Variant {
    /// `--online SHARE`.
    pub online: Option<f64>,
    /// `--fleet MIX`.
    pub fleet: Option<Fleet>,
}

impl Variant {
    pub fn is_plain(&self) -> bool {
        self.online.is_none() && self.fleet.is_none()
    }

    /// The number of robots of a draw: `robots` if given (a fleet mix must then have as many),
    /// else the mix's, else `default`.
    pub fn robots(&self, robots: Option<u32>, default: u32) -> Result<u32, String> {
        match (robots, &self.fleet) {
            (Some(m), Some(f)) if f.robots() != m => Err(format!(
                "--fleet \"{f}\" has {} robots, --robots says {m}",
                f.robots()
            )),
            (Some(m), _) => Ok(m),
            (None, Some(f)) => Ok(f.robots()),
            (None, None) => Ok(default),
        }
    }

    /// Applies the variant to a draw of `seed`.
    pub fn apply(&self, s: &mut Scenario, seed: u64) -> Result<(), String> {
        if let Some(f) = &self.fleet {
            f.apply(s)?;
        }
        if let Some(share) = self.online {
            release_online(s, share, seed);
        }
        Ok(())
    }

    /// How the variant reads in a report: `online 0.3, fleet 4:speed=0.02;2`, or empty.
    pub fn label(&self) -> String {
        let mut parts = Vec::new();
        if let Some(share) = self.online {
            parts.push(format!("online {share}"));
        }
        if let Some(f) = &self.fleet {
            parts.push(format!("fleet {f}"));
        }
        parts.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preset::Preset;

    #[test]
    fn a_fleet_mix_parses_prints_and_applies_in_robot_order() {
        let f: Fleet = "4:speed=0.01,capacity=6; 2:speed=0.02,capacity=3;1"
            .parse()
            .expect("valid");
        assert_eq!(f.robots(), 7);
        assert_eq!(
            f.to_string(),
            "4:speed=0.01,capacity=6;2:speed=0.02,capacity=3;1"
        );
        assert_eq!(f.to_string().parse::<Fleet>(), Ok(f.clone()));
        let mut s = Preset::Bigcam.generate(10, 7, 3);
        f.apply(&mut s).expect("7 robots");
        s.validate().expect("valid");
        let v = s.robots.values();
        assert_eq!((v[3].speed, v[3].capacity), (0.01, 6));
        assert_eq!((v[4].speed, v[4].capacity, v[4].max_range), (0.02, 3, 4.0));
        assert_eq!((v[5].speed, v[5].capacity), (0.02, 3));
        assert_eq!(s.robots.overrides.len(), 6, "robot 6 has the defaults");
        let mut other = Preset::Bigcam.generate(10, 6, 3);
        let m = f.apply(&mut other).expect_err("6 robots");
        assert!(m.contains("has 7 robots, the scenario 6"), "{m}");
    }

    #[test]
    fn a_bad_fleet_mix_is_refused_naming_the_part() {
        let cases = [
            (
                "4:speed=0.01;x:capacity=3",
                "group 2 (\"x:capacity=3\"): expected COUNT",
            ),
            (
                "0:speed=1",
                "group 1 (\"0:speed=1\"): the count must be >= 1",
            ),
            (
                "2:speed=-1",
                "group 1 (\"2:speed=-1\"): speed: must be finite and > 0, got -1",
            ),
            (
                "2:speed=fast",
                "group 1 (\"2:speed=fast\"): speed: \"fast\" is not a number",
            ),
            (
                "1;2:capacity=0",
                "group 2 (\"2:capacity=0\"): capacity: must be >= 1, got 0",
            ),
            ("2:capacity=2.5", "capacity: \"2.5\" is not a whole number"),
            ("2:max_range=2e6", "max_range: must be <= 1e6 km"),
            ("2:colour=red", "unknown key \"colour\""),
            ("2:speed", "expected KEY=VALUE, got \"speed\""),
            ("2:speed=1,speed=2", "speed is given twice"),
            ("6000;6000", "the groups hold 12000 robots, more than 10000"),
            ("", "group 1 (\"\"): expected COUNT"),
        ];
        for (text, want) in cases {
            let m = text.parse::<Fleet>().expect_err(text);
            assert!(m.contains(want), "{text}: {m}");
        }
    }

    #[test]
    fn an_online_share_releases_that_many_tasks_within_half_their_deadline() {
        let base = Preset::Capamtd.generate(40, 4, 9);
        let mut s = base.clone();
        release_online(&mut s, 0.25, 9);
        s.validate().expect("valid");
        let released: Vec<_> = s.tasks.iter().filter(|t| t.release > 0.0).collect();
        assert_eq!(released.len(), 10);
        assert!(released.iter().all(|t| t.release < 0.5 * t.deadline));
        // Only the releases differ from the preset's draw; the same seed gives the same file.
        for (a, b) in s.tasks.iter().zip(&base.tasks) {
            assert_eq!(
                (a.x, a.y, a.demand, a.deadline),
                (b.x, b.y, b.demand, b.deadline)
            );
        }
        let mut again = base.clone();
        release_online(&mut again, 0.25, 9);
        assert_eq!(again.to_json(), s.to_json());
        let mut other = base.clone();
        release_online(&mut other, 0.25, 10);
        assert_ne!(other.to_json(), s.to_json());
        let mut none = base.clone();
        release_online(&mut none, 0.0, 9);
        assert_eq!(none.to_json(), base.to_json());
        let mut all = base.clone();
        release_online(&mut all, 1.0, 9);
        assert!(all.tasks.iter().all(|t| t.release > 0.0));
        assert_eq!(parse_share("0.3"), Ok(0.3));
        assert!(parse_share("1.5").is_err() && parse_share("-0.1").is_err());
        assert!(parse_share("NaN").is_err());
    }
}
