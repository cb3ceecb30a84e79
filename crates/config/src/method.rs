//! The learning methods.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::adversarial::AdversarialMethod;

/// A learning method, spelled in configs, sweep files and the store as [`Method::as_str`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Behaviour cloning.
    Bc,
    /// BMIL: backwards model + backwards traces (the paper's Algorithm 1).
    Bmil,
    /// The forwards-model ablation of BMIL (the paper's Table 2).
    BmilFwd,
    /// VINS (Luo et al. 2020), the value-based baseline.
    Vins,
    /// DAgger (Ross et al. 2011): the expert labels the states the learner visits. Interactive:
    /// it queries the env and the expert while training.
    Dagger,
    /// DART (Laskey et al. 2017): the demonstrator's actions are noised, the labels are its
    /// intended actions. Interactive: it runs the expert while training.
    Dart,
    /// Goal-conditioned BC with hindsight relabelling: pi(a | s, g), g a later state of the
    /// same demo; acting with the task's goal.
    Gcbc,
}

impl Method {
    /// Every method, in the order tables list them.
    pub const ALL: [Method; 7] = [
        Method::Bc,
        Method::Bmil,
        Method::BmilFwd,
        Method::Vins,
        Method::Dagger,
        Method::Dart,
        Method::Gcbc,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Method::Bc => "bc",
            Method::Bmil => "bmil",
            Method::BmilFwd => "bmil-fwd",
            Method::Vins => "vins",
            Method::Dagger => "dagger",
            Method::Dart => "dart",
            Method::Gcbc => "gcbc",
        }
    }

    /// The known spellings, for messages.
    pub fn known() -> String {
        Self::ALL.map(Method::as_str).join(", ")
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A name that is not a method.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown method '{name}'; known: {}", Method::known())]
pub struct UnknownMethod {
    pub name: String,
}

impl FromStr for Method {
    type Err = UnknownMethod;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::ALL
            .into_iter()
            .find(|m| m.as_str() == s)
            .ok_or_else(|| UnknownMethod {
                name: s.to_string(),
            })
    }
}

/// Parses every name; the error names the first that is not a method.
pub fn parse_all<S: AsRef<str>>(names: &[S]) -> Result<Vec<Method>, UnknownMethod> {
    names.iter().map(|n| n.as_ref().parse()).collect()
}

/// A row of a table: a method (`bmil`) or a named variant of one (`bmil-ref`, `bmil-resample`),
/// whose configs are `configs/experiments/<row>/<env>.toml`. Sweep files list rows, the store
/// keeps the row in `jobs.method`, and a variant's configs name its method in `method`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Row {
    name: String,
    method: Method,
}

/// A name that is neither a method nor `<method>-<variant>`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "'{name}' is neither a method ({}) nor a variant of one (<method>-<variant>, the variant of \
     lowercase letters, digits and '-')",
    Method::known()
)]
pub struct UnknownRow {
    pub name: String,
}

impl Row {
    /// The method's own row.
    pub fn of(method: Method) -> Self {
        Row {
            name: method.as_str().to_string(),
            method,
        }
    }

    /// `method`'s row, or that of its variant `variant`; refused when `<method>-<variant>`
    /// would not read back as this method's variant (`bmil` with `fwd` reads as `bmil-fwd`).
    pub fn new(method: Method, variant: Option<&str>) -> Result<Self, UnknownRow> {
        let Some(v) = variant else {
            return Ok(Row::of(method));
        };
        let name = format!("{method}-{v}");
        match name.parse::<Row>() {
            Ok(row) if row.method == method && row.variant() == Some(v) => Ok(row),
            _ => Err(UnknownRow { name }),
        }
    }

    /// The row as sweep files, directories and the store spell it.
    pub fn as_str(&self) -> &str {
        &self.name
    }

    /// The method the row runs.
    pub fn method(&self) -> Method {
        self.method
    }

    /// The variant's name (`ref` of `bmil-ref`); `None` for a method's own row.
    pub fn variant(&self) -> Option<&str> {
        self.name
            .strip_prefix(self.method.as_str())
            .and_then(|rest| rest.strip_prefix('-'))
    }
}

impl fmt::Display for Row {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name)
    }
}

impl FromStr for Row {
    type Err = UnknownRow;

    /// A method's name, or the longest method name followed by `-` and a variant
    /// (`bmil-fwd-x` is a variant of `bmil-fwd`). The names of the adversarial methods
    /// (`bc-pooled`) are theirs, never a variant's.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if let Ok(method) = s.parse::<Method>() {
            return Ok(Row::of(method));
        }
        if s.parse::<AdversarialMethod>().is_ok() {
            return Err(UnknownRow {
                name: s.to_string(),
            });
        }
        let variant_ok = |v: &str| {
            !v.is_empty()
                && v.len() <= 32
                && !v.starts_with('-')
                && !v.ends_with('-')
                && v.chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-')
        };
        Method::ALL
            .into_iter()
            .filter(|m| {
                s.strip_prefix(m.as_str())
                    .and_then(|rest| rest.strip_prefix('-'))
                    .is_some_and(variant_ok)
            })
            .max_by_key(|m| m.as_str().len())
            .map(|method| Row {
                name: s.to_string(),
                method,
            })
            .ok_or_else(|| UnknownRow {
                name: s.to_string(),
            })
    }
}

/// Parses every row name; the error names the first that is not one.
pub fn parse_rows<S: AsRef<str>>(names: &[S]) -> Result<Vec<Row>, UnknownRow> {
    names.iter().map(|n| n.as_ref().parse()).collect()
}

/// The two kinds of sweep job: an experiment (a [`Row`] on one env, `configs/experiments/
/// <row>/<env>.toml`, counted on S_0 and S_R) and an adversarial study (an
/// [`AdversarialMethod`] on several dynamics, `configs/experiments/<method>/<study>.toml`,
/// evaluated over a grid of dynamics). The store keeps the name in `jobs.method` and the kind
/// in `jobs.kind`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum JobMethod {
    Experiment(Row),
    Adversarial(AdversarialMethod),
}

/// The kind of a [`JobMethod`], spelled `experiment` / `adversarial` in the store and the
/// protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum JobKind {
    Experiment,
    Adversarial,
}

impl JobKind {
    pub const ALL: [JobKind; 2] = [JobKind::Experiment, JobKind::Adversarial];

    pub fn as_str(self) -> &'static str {
        match self {
            JobKind::Experiment => "experiment",
            JobKind::Adversarial => "adversarial",
        }
    }
}

impl fmt::Display for JobKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A name that is not a job kind.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown job kind '{name}'; known: experiment, adversarial")]
pub struct UnknownKind {
    pub name: String,
}

impl FromStr for JobKind {
    type Err = UnknownKind;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        JobKind::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| UnknownKind {
                name: s.to_string(),
            })
    }
}

/// A name that is neither a row nor an adversarial method.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "'{name}' is neither a method ({}), a variant of one (<method>-<variant>) nor an adversarial \
     method ({})",
    Method::known(),
    AdversarialMethod::ALL.map(AdversarialMethod::as_str).join(", ")
)]
pub struct UnknownJobMethod {
    pub name: String,
}

impl JobMethod {
    pub fn as_str(&self) -> &str {
        match self {
            JobMethod::Experiment(row) => row.as_str(),
            JobMethod::Adversarial(m) => m.as_str(),
        }
    }

    pub fn kind(&self) -> JobKind {
        match self {
            JobMethod::Experiment(_) => JobKind::Experiment,
            JobMethod::Adversarial(_) => JobKind::Adversarial,
        }
    }

    /// The row of an experiment job.
    pub fn row(&self) -> Option<&Row> {
        match self {
            JobMethod::Experiment(row) => Some(row),
            JobMethod::Adversarial(_) => None,
        }
    }
}

impl fmt::Display for JobMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for JobMethod {
    type Err = UnknownJobMethod;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if let Ok(m) = s.parse::<AdversarialMethod>() {
            return Ok(JobMethod::Adversarial(m));
        }
        s.parse::<Row>()
            .map(JobMethod::Experiment)
            .map_err(|_| UnknownJobMethod {
                name: s.to_string(),
            })
    }
}

/// Parses every job method name; the error names the first that is not one.
pub fn parse_job_methods<S: AsRef<str>>(names: &[S]) -> Result<Vec<JobMethod>, UnknownJobMethod> {
    names.iter().map(|n| n.as_ref().parse()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spellings_round_trip_through_serde_and_from_str() {
        for m in Method::ALL {
            assert_eq!(m.as_str().parse::<Method>(), Ok(m));
            let json = format!("\"{}\"", m.as_str());
            let via_serde: Method = serde_json_like(&json);
            assert_eq!(via_serde, m);
        }
        let e = "bmil_fwd".parse::<Method>().expect_err("not a method");
        assert!(e.to_string().contains("bmil-fwd"), "{e}");
        assert_eq!(parse_all(&["bc", "nope"]).expect_err("nope").name, "nope");
    }

    #[test]
    fn job_methods_are_rows_or_adversarial_methods() {
        let m: JobMethod = "bc-pooled".parse().expect("adversarial");
        assert_eq!(m, JobMethod::Adversarial(AdversarialMethod::BcPooled));
        assert_eq!((m.kind(), m.as_str()), (JobKind::Adversarial, "bc-pooled"));
        assert!("bc-pooled".parse::<Row>().is_err(), "not a variant of bc");
        let m: JobMethod = "bmil-ref".parse().expect("a row");
        assert_eq!(m.kind(), JobKind::Experiment);
        assert_eq!(m.row().map(Row::method), Some(Method::Bmil));
        assert!(parse_job_methods(&["rime", "gail"]).is_err());
        assert_eq!("adversarial".parse::<JobKind>(), Ok(JobKind::Adversarial));
        assert!("rl".parse::<JobKind>().is_err());
    }

    #[test]
    fn rows_are_methods_or_their_named_variants() {
        let r: Row = "bmil".parse().expect("a method is a row");
        assert_eq!((r.method(), r.variant()), (Method::Bmil, None));
        let r: Row = "bmil-ref".parse().expect("a variant");
        assert_eq!((r.method(), r.variant()), (Method::Bmil, Some("ref")));
        assert_eq!(r.as_str(), "bmil-ref");
        let r: Row = "bmil-fwd".parse().expect("a method, not a variant of bmil");
        assert_eq!((r.method(), r.variant()), (Method::BmilFwd, None));
        let r: Row = "bmil-fwd-long-10".parse().expect("a variant of bmil-fwd");
        assert_eq!(
            (r.method(), r.variant()),
            (Method::BmilFwd, Some("long-10"))
        );
        for bad in [
            "", "bmil-", "bmil--x", "bmil-Ref", "bmil_ref", "gail-x", "bmilx", "bc-a/b",
        ] {
            let e = bad.parse::<Row>().expect_err(bad);
            assert_eq!(e.name, bad);
            assert!(e.to_string().contains("<method>-<variant>"), "{e}");
        }
        assert_eq!(
            parse_rows(&["bc", "vins-x", "nope"])
                .expect_err("nope")
                .name,
            "nope"
        );
    }

    fn serde_json_like(quoted: &str) -> Method {
        #[derive(Deserialize)]
        struct W {
            m: Method,
        }
        let w: W = toml::from_str(&format!("m = {quoted}")).expect("toml");
        w.m
    }
}
