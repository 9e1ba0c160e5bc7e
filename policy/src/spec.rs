//! Which policy each robot runs: `--policy expert | feas-rnd | FILE.onnx | CONFIG.json`.
//!
//! A per-robot config is a JSON file:
//!
//! ```json
//! {
//!   "format": "mrta-policy-config/1",
//!   "default": "expert",
//!   "robots": { "0": "policies/a.onnx", "3": "feas-rnd" },
//!   "sample": false,
//!   "epsilon": 1.0
//! }
//! ```
//!
//! `default` is required; `robots` maps a robot index to a policy (a name or a `.onnx` path,
//! relative to the config's folder); `sample` and `epsilon`, when given, replace the command
//! line's. Each distinct file is loaded and optimised once per process and shared by the robots
//! that use it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use mrta_common::decision::{BuiltinPolicy, Policy};
use mrta_common::files::{read_bounded_string, FileError, CONFIG_FILE_MAX};
use serde::Deserialize;

use crate::contract::{Kind, Output};
use crate::model::{LoadError, LoadedModel};
use crate::onnx_policy::{OnnxPolicy, Sampling};

/// The `format` tag of a per-robot policy config.
pub const CONFIG_FORMAT: &str = "mrta-policy-config/1";

/// Why a `--policy` value cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    #[error(
        "unknown policy {0:?}; expected `expert`, `feas-rnd`, a policy file `*.onnx` or a \
         per-robot config `*.json`"
    )]
    Unknown(String),
    #[error(transparent)]
    Load(#[from] LoadError),
    #[error("policy config {path}: {message}")]
    Config { path: PathBuf, message: String },
    /// Not a regular file, or over [`mrta_common::files::CONFIG_FILE_MAX`]: refused unread.
    #[error(transparent)]
    File(mrta_common::files::FileError),
    #[error(
        "--sample: the policy {path} declares no `weight_std` (incentive) or `log_factor_std` \
         (residual) output, so its weights cannot be drawn; use it greedily (without --sample)"
    )]
    NoStd { path: String },
    #[error("--epsilon must be a number in [0, 1], got {0}")]
    Epsilon(f64),
    #[error(
        "policy config names robot {robot}, but the scenario has {robots} robots (indices 0 to \
         {last})"
    )]
    NoSuchRobot { robot: u32, robots: u32, last: u32 },
}

/// One policy, ready to instantiate.
#[derive(Clone, Debug)]
enum Choice {
    Builtin(BuiltinPolicy),
    Onnx {
        model: Arc<LoadedModel>,
        name: String,
        sampling: Sampling,
    },
}

/// A loaded policy file, for provenance.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PolicyFile {
    pub path: String,
    pub sha256: String,
    pub name: String,
}

/// What `--policy` selected: a policy per robot, with a default.
#[derive(Clone, Debug)]
pub struct PolicySpec {
    text: String,
    default: Choice,
    robots: BTreeMap<u32, Choice>,
    fallbacks: Arc<AtomicU64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigFile {
    format: String,
    default: String,
    #[serde(default)]
    robots: BTreeMap<String, String>,
    sample: Option<bool>,
    epsilon: Option<f64>,
}

/// Loads each path once.
#[derive(Default)]
struct Loader {
    loaded: BTreeMap<PathBuf, Arc<LoadedModel>>,
}

impl Loader {
    fn choice(
        &mut self,
        value: &str,
        base: &Path,
        sampling: Sampling,
    ) -> Result<Choice, SpecError> {
        if let Some(b) = BuiltinPolicy::parse(value) {
            return Ok(Choice::Builtin(b));
        }
        if !value.ends_with(".onnx") {
            return Err(SpecError::Unknown(value.to_string()));
        }
        let path = base.join(value);
        let key = std::fs::canonicalize(&path).unwrap_or_else(|_| path.clone());
        let model = match self.loaded.get(&key) {
            Some(m) => m.clone(),
            None => {
                let m = Arc::new(LoadedModel::load(&path)?);
                self.loaded.insert(key, m.clone());
                m
            }
        };
        let no_std = match model.contract.kind {
            Kind::Incentive => model.weight_std().is_none(),
            Kind::Residual => model.output(Output::LogFactorStd).is_none(),
            Kind::Direct => false,
        };
        if sampling.sample && no_std {
            return Err(SpecError::NoStd {
                path: model.source.clone(),
            });
        }
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let label = if model.contract.name.is_empty() {
            stem
        } else {
            model.contract.name.clone()
        };
        let name = format!("onnx:{label} sha256:{}", &model.sha256[..12]);
        Ok(Choice::Onnx {
            model,
            name,
            sampling,
        })
    }
}

fn check_epsilon(e: f64) -> Result<(), SpecError> {
    if e.is_finite() && (0.0..=1.0).contains(&e) {
        Ok(())
    } else {
        Err(SpecError::Epsilon(e))
    }
}

impl PolicySpec {
    /// Parses a `--policy` value; loads and checks every file it names.
    pub fn parse(value: &str, sampling: Sampling) -> Result<PolicySpec, SpecError> {
        check_epsilon(sampling.epsilon)?;
        let mut loader = Loader::default();
        let (default, robots) = if value.ends_with(".json") {
            Self::config(Path::new(value), sampling, &mut loader)?
        } else {
            (
                loader.choice(value, Path::new(""), sampling)?,
                BTreeMap::new(),
            )
        };
        Ok(PolicySpec {
            text: value.to_string(),
            default,
            robots,
            fallbacks: Arc::new(AtomicU64::new(0)),
        })
    }

    fn config(
        path: &Path,
        sampling: Sampling,
        loader: &mut Loader,
    ) -> Result<(Choice, BTreeMap<u32, Choice>), SpecError> {
        let err = |message: String| SpecError::Config {
            path: path.to_path_buf(),
            message,
        };
        let text =
            read_bounded_string(path, CONFIG_FILE_MAX, "policy config").map_err(|e| match e {
                FileError::Read { source, .. } => err(source.to_string()),
                other => SpecError::File(other),
            })?;
        let file: ConfigFile = serde_json::from_str(&text).map_err(|e| err(e.to_string()))?;
        if file.format != CONFIG_FORMAT {
            return Err(err(format!(
                "field `format` is {:?}; expected {CONFIG_FORMAT:?}",
                file.format
            )));
        }
        let mut sampling = sampling;
        if let Some(s) = file.sample {
            sampling.sample = s;
        }
        if let Some(e) = file.epsilon {
            check_epsilon(e).map_err(|e| err(format!("field `epsilon`: {e}")))?;
            sampling.epsilon = e;
        }
        let base = path.parent().unwrap_or(Path::new(""));
        let nested = |v: &str| v.ends_with(".json");
        if nested(&file.default) {
            return Err(err(
                "field `default`: a config cannot name another config".into()
            ));
        }
        let default = loader.choice(&file.default, base, sampling)?;
        let mut robots = BTreeMap::new();
        for (key, value) in &file.robots {
            let k: u32 = key.parse().map_err(|_| {
                err(format!(
                    "field `robots`: key {key:?} is not a robot index (0, 1, ...)"
                ))
            })?;
            if nested(value) {
                return Err(err(format!(
                    "field `robots.{key}`: a config cannot name another config"
                )));
            }
            robots.insert(k, loader.choice(value, base, sampling)?);
        }
        Ok((default, robots))
    }

    /// The `--policy` value this came from.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// Checks that every robot the config names exists.
    pub fn check_robots(&self, robots: u32) -> Result<(), SpecError> {
        match self.robots.keys().find(|&&k| k >= robots) {
            Some(&robot) => Err(SpecError::NoSuchRobot {
                robot,
                robots,
                last: robots.saturating_sub(1),
            }),
            None => Ok(()),
        }
    }

    fn choice(&self, robot: u32) -> &Choice {
        self.robots.get(&robot).unwrap_or(&self.default)
    }

    /// The name robot `robot`'s policy reports (`expert`, `feas-rnd`, `onnx:NAME sha256:..`),
    /// without instantiating it.
    pub fn policy_name(&self, robot: u32) -> String {
        match self.choice(robot) {
            Choice::Builtin(b) => b.instantiate(0, robot).name().to_string(),
            Choice::Onnx { name, .. } => name.clone(),
        }
    }

    /// Robot `robot`'s policy under the run's `seed`. ONNX plans are shared, not reloaded.
    pub fn instantiate(&self, seed: u64, robot: u32) -> Box<dyn Policy> {
        match self.choice(robot) {
            Choice::Builtin(b) => b.instantiate(seed, robot),
            Choice::Onnx {
                model,
                name,
                sampling,
            } => Box::new(OnnxPolicy::new(
                model.clone(),
                name.clone(),
                seed,
                robot,
                *sampling,
                self.fallbacks.clone(),
            )),
        }
    }

    /// Fallbacks to the expert rule so far, over every instance this spec made.
    pub fn fallbacks(&self) -> u64 {
        self.fallbacks.load(Ordering::Relaxed)
    }

    /// The policy files in use (for a result's provenance), each once.
    pub fn files(&self) -> Vec<PolicyFile> {
        let mut out: Vec<PolicyFile> = Vec::new();
        for c in std::iter::once(&self.default).chain(self.robots.values()) {
            if let Choice::Onnx { model, name, .. } = c {
                if !out
                    .iter()
                    .any(|f| f.sha256 == model.sha256 && f.path == model.source)
                {
                    out.push(PolicyFile {
                        path: model.source.clone(),
                        sha256: model.sha256.clone(),
                        name: name.clone(),
                    });
                }
            }
        }
        out
    }

    /// Every file it loaded shares its topological task graphs with the other processes of
    /// this host through `dir` (`mrta_policy::td`, robot-node `--td-cache`).
    pub fn share_td_through(&self, dir: &std::path::Path) {
        for c in std::iter::once(&self.default).chain(self.robots.values()) {
            if let Choice::Onnx { model, .. } = c {
                model.td.share_through(dir.to_path_buf());
            }
        }
    }

    /// The loaded model robot `robot` runs, if it runs one.
    pub fn model(&self, robot: u32) -> Option<&Arc<LoadedModel>> {
        match self.choice(robot) {
            Choice::Onnx { model, .. } => Some(model),
            Choice::Builtin(_) => None,
        }
    }
}
